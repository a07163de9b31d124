"""Bit-accurate simulation of a `QNetwork`, vectorised over a batch, in Lava's fixed-point semantics.

Per timestep and layer, as Lava's PyLifModelBitAcc / PyDenseModelBitAcc / PyConvModelFixed do:
1. the synapse sends the activation it computed in the previous step (one step of delay per layer)
   and computes a new one from this step's input spikes (dense: shift(W s, weight_exp); conv:
   24-bit signed wrap of conv(s, W));
2. u = sign(u (4096 - du - 1)) (|u (4096 - du - 1)| >> 12) + (a_in << 6), wrapped once into 24 bits
   (x > 2^23 -> x - 2^24; x <= -2^23 -> x + 2^24, Lava's exact rule);
3. v = sign(v (4096 - dv)) (|v (4096 - dv)| >> 12) + u + (bias_mant << bias_exp), clipped to +-(2^23 - 1);
4. spike where v > vth << 6, then v = 0 there (u is kept).
Because synapses are linear and the graph feeds forward, each layer's synaptic input for all
timesteps is one batched matrix product over [T * N] rows (float32 BLAS while every partial sum is
an integer below 2^24, so exact; float64 otherwise), then the neuron loop runs over timesteps.

Array layouts: inputs are spikes [T, N, C, H, W] or [T, N, features]; outputs [T, N, n_out].
A network of L layers is run for T + L steps on input padded with L zero steps (`run_steps`), so that
the last input step reaches the output; `aligned_output` cuts the output back to the T input steps.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hw_targets.loihi.layers import QLayer, QNetwork

UV_MAX = 2 ** 23            # 24-bit signed state
DECAY_UNITY = 4096          # 12-bit decays
FLOAT32_EXACT = 2 ** 24     # integers below this add exactly in float32
ROW_CHUNK_VALUES = 1 << 23  # im2col values per chunk (32 MB of float32)


def _int32(x: np.ndarray) -> np.ndarray:
    """Two's-complement int32 wrap of int64 values (Lava's np.int32 casts)."""
    return ((x + 2 ** 31) & 0xFFFFFFFF) - 2 ** 31


def _decay(x: np.ndarray, factor: int) -> np.ndarray:
    """sign(x f) (|x f| >> 12), as Lava computes it in int64."""
    prod = x * factor
    return np.where(prod < 0, -((-prod) >> 12), prod >> 12)


def _exact_dtype(weight: np.ndarray) -> type:
    w = np.abs(weight.reshape(weight.shape[0], -1))
    return np.float32 if float(w.sum(axis=1).max(initial=0)) < FLOAT32_EXACT else np.float64


def _im2col(x: np.ndarray, layer: QLayer) -> np.ndarray:
    """[B, C, H, W] -> [B, Ho, Wo, C, kh, kw] view-copy of the receptive fields."""
    kh, kw = layer.weight.shape[2:]
    (sh, sw), (ph, pw), (dh, dw) = layer.stride, layer.padding, layer.dilation
    if ph or pw:
        x = np.pad(x, ((0, 0), (0, 0), (ph, ph), (pw, pw)))
    ho, wo = layer.output_shape[1:]
    b, c = x.shape[:2]
    s = x.strides
    return np.lib.stride_tricks.as_strided(
        x, shape=(b, ho, wo, c, kh, kw),
        strides=(s[0], s[2] * sh, s[3] * sw, s[1], s[2] * dh, s[3] * dw), writeable=False)


def synaptic_input(layer: QLayer, spikes: np.ndarray) -> np.ndarray:
    """Activation a layer's synapses compute from input spikes [R, n_in] -> int64 [R, n_out]."""
    rows = spikes.shape[0]
    out = np.zeros((rows, layer.n_out), np.int64)
    if layer.kind == "identity":                  # netx input neuron: a_in is the spike itself
        return spikes.astype(np.int64)
    active = np.flatnonzero(spikes.any(axis=1))
    if active.size == 0:
        return out
    dtype = _exact_dtype(layer.weight)
    if layer.kind == "dense":
        w = layer.weight.astype(dtype)
        acc = np.rint(spikes[active].astype(dtype) @ w.T).astype(np.int64)
        e = layer.weight_exp
        out[active] = (acc << e) if e > 0 else (acc >> -e)
        return out
    cin, h, w_ = layer.input_shape
    cout = layer.output_shape[0]
    g = layer.groups
    kh, kw = layer.weight.shape[2:]
    per_row = layer.n_out // cout * cin * kh * kw
    chunk = max(1, ROW_CHUNK_VALUES // max(per_row, 1))
    wmat = layer.weight.astype(dtype).reshape(g, cout // g, -1)            # [g, Cout/g, Cin/g*kh*kw]
    for start in range(0, active.size, chunk):
        idx = active[start:start + chunk]
        x = spikes[idx].reshape(-1, cin, h, w_).astype(dtype)
        cols = _im2col(x, layer)                                            # [b, Ho, Wo, Cin, kh, kw]
        b, ho, wo = cols.shape[:3]
        res = np.empty((b, cout, ho, wo), dtype)
        cg = cin // g
        for gi in range(g):
            part = np.ascontiguousarray(cols[:, :, :, gi * cg:(gi + 1) * cg]).reshape(b * ho * wo, -1)
            res[:, gi * (cout // g):(gi + 1) * (cout // g)] = (
                (part @ wmat[gi].T).reshape(b, ho, wo, -1).transpose(0, 3, 1, 2))
        acc = np.rint(res).astype(np.int64).reshape(b, -1)
        out[idx] = ((acc + UV_MAX) % (2 * UV_MAX)) - UV_MAX                  # Lava conv: 24-bit signed clamp
    return out


@dataclass
class NeuronTrace:
    """Per-timestep neuron state of one layer, int64 [T, N, n_out] (only when recording)."""

    u: np.ndarray
    v: np.ndarray


@dataclass
class LayerActivity:
    """What one layer did over the run: inputs, activity and outputs (bool [T, N, n])."""

    spikes_in: np.ndarray
    active: np.ndarray
    spikes_out: np.ndarray
    trace: NeuronTrace | None = None


def neuron_steps(layer: QLayer, a_in: np.ndarray, record: bool = False
                 ) -> tuple[np.ndarray, np.ndarray, NeuronTrace | None]:
    """Run the CUBA neuron over a_in int64 [T, N, n]; returns (spikes, active, trace)."""
    steps, n, width = a_in.shape
    u = np.zeros((n, width), np.int64)
    v = np.zeros((n, width), np.int64)
    bias = layer.effective_bias()[None, :]
    has_bias = bool(np.any(bias))
    fu = DECAY_UNITY - (layer.du + 1)
    fv = DECAY_UNITY - layer.dv
    vth = int(layer.vth) << 6
    spikes = np.zeros((steps, n, width), bool)
    active = np.zeros((steps, n, width), bool)
    trace = NeuronTrace(np.zeros_like(a_in), np.zeros_like(a_in)) if record else None
    for t in range(steps):
        a = a_in[t]
        act = (a != 0) | (u != 0) | (v != 0)
        active[t] = act | has_bias
        x = _int32(_decay(u, fu) + _int32(a << 6))
        u = np.where(x > UV_MAX, x - 2 * UV_MAX, np.where(x <= -UV_MAX, x + 2 * UV_MAX, x))
        v = np.clip(_decay(v, fv) + u + bias, -UV_MAX + 1, UV_MAX - 1)
        s = v > vth
        spikes[t] = s
        v = np.where(s, 0, v)
        if record:
            trace.u[t] = u
            trace.v[t] = v
    return spikes, active, trace


def delay(layer: QLayer) -> int:
    """Steps a layer adds: 1 for a synapse (its activation buffer), 0 for a netx input neuron."""
    return 0 if layer.kind == "identity" else 1


def latency_steps(net: QNetwork) -> int:
    return sum(delay(layer) for layer in net.layers)


def run_steps(net: QNetwork, timesteps: int) -> int:
    return timesteps + latency_steps(net)


def simulate(net: QNetwork, spikes: np.ndarray, record: bool = False,
             observe: Callable[[int, LayerActivity], None] | None = None) -> tuple[np.ndarray, list[NeuronTrace]]:
    """Run `net` on input spikes [T, N, *input_shape] for T + L steps (zero-padded).

    Returns output spikes bool [T + L, N, n_out] and, with record=True, each layer's u/v trace.
    `observe(k, activity)` sees each layer's activity (for counters) before it is dropped.
    """
    spikes = np.asarray(spikes)
    steps, n = spikes.shape[:2]
    total = run_steps(net, steps)
    flat = np.zeros((total, n, int(np.prod(spikes.shape[2:]))), bool)
    flat[:steps] = spikes.reshape(steps, n, -1) != 0
    traces = []
    for k, layer in enumerate(net.layers):
        if flat.shape[2] != layer.n_in:
            raise ValueError(f"layer {layer.name!r} expects {layer.n_in} inputs, got {flat.shape[2]}")
        syn = synaptic_input(layer, flat.reshape(total * n, -1)).reshape(total, n, -1)
        if delay(layer):
            a_in = np.zeros_like(syn)
            a_in[1:] = syn[:-1]                                             # one step of synaptic delay
        else:
            a_in = syn
        out, active, trace = neuron_steps(layer, a_in, record)
        if observe is not None:
            observe(k, LayerActivity(flat, active, out, trace))
        if record:
            traces.append(trace)
        flat = out
    return flat, traces


def aligned_output(net: QNetwork, output: np.ndarray, timesteps: int) -> np.ndarray:
    """The output steps that answer input steps 0..T-1: output[L : L + T]."""
    lag = latency_steps(net)
    return output[lag:lag + timesteps]
