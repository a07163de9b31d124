"""Random deployable-SNN NIR graphs, lava-dl-style integer networks and input spikes (tests, golden files,
benchmarks).

The graphs look like what `toolchain` exports for the deployable SNN: Input [2, H, W] -> (Conv2d ->
LIF)* -> Flatten -> (Affine -> LIF)+ -> Output, LIF as SpikingJelly's (tau = tau_sj dt, r = tau_sj,
v_leak = 0, v_threshold = 1, v_reset = 0), metadata dt, timesteps, vote_size, input_encoding.

`lava_dl_network` is what a lava-dl user's netx file holds after slayer training: CUBA blocks whose
current and voltage decays are both real (lava-dl's `current_decay`, `voltage_decay` as 12-bit
fractions: iDecay, vDecay), weights and threshold on slayer's 2^6 grid (8-bit even mantissas,
vThMant = threshold * 64), no bias.
"""

from __future__ import annotations

import numpy as np

import nir
from hw_targets.geometry import conv_output_size
from hw_targets.loihi.layers import QLayer, QNetwork


def _lif(shape: tuple[int, ...], tau_sj: float, dt: float) -> nir.LIF:
    ones = np.ones(shape)
    return nir.LIF(tau=ones * tau_sj * dt, r=ones * tau_sj, v_leak=ones * 0.0, v_threshold=ones,
                   v_reset=ones * 0.0)


def _if(shape: tuple[int, ...], dt: float) -> nir.IF:
    ones = np.ones(shape)
    return nir.IF(r=ones / dt, v_threshold=ones, v_reset=ones * 0.0)     # as toolchain exports IFNode


def deployable_graph(seed: int = 0, input_hw: tuple[int, int] = (16, 16), channels: tuple[int, ...] = (4, 8),
                     dense: tuple[int, ...] = (2 * 5,), tau_sj: float = 2.0, dt: float = 1e-3,
                     weight_gain: float = 1.5, pool_first: bool = False, timesteps: int = 8,
                     vote_size: int = 5, neuron: str = "LIF", bias_std: float = 0.05) -> nir.NIRGraph:
    """A random graph of 3x3 stride-2 padding-1 convolutions and dense layers; optional 2x2 sum pool.

    neuron "LIF" (SpikingJelly LIF) or "IF" (SpikingJelly IFNode as exported: r = 1/dt).
    """
    rng = np.random.default_rng(seed)
    _lif_or_if = (lambda shape, tau, step: _if(shape, step)) if neuron == "IF" else _lif
    nodes: dict[str, nir.NIRNode] = {"input": nir.Input(input_type={"input": np.array([2, *input_hw])})}
    edges = []
    prev, shape = "input", (2, *input_hw)
    if pool_first:
        nodes["pool0"] = nir.SumPool2d(kernel_size=np.array([2, 2]), stride=np.array([2, 2]),
                                       padding=np.array([0, 0]))
        edges.append((prev, "pool0"))
        prev, shape = "pool0", (2, input_hw[0] // 2, input_hw[1] // 2)
    for i, cout in enumerate(channels):
        cin = shape[0]
        w = rng.normal(0, weight_gain / np.sqrt(cin * 9), (cout, cin, 3, 3))
        b = rng.normal(0, bias_std, cout)
        hw = tuple((s + 2 - 3) // 2 + 1 for s in shape[1:])
        nodes[f"conv{i}"] = nir.Conv2d(input_shape=shape[1:], weight=w, stride=(2, 2), padding=(1, 1),
                                       dilation=(1, 1), groups=1, bias=b)
        nodes[f"lif{i}"] = _lif_or_if((cout, *hw), tau_sj, dt)
        edges += [(prev, f"conv{i}"), (f"conv{i}", f"lif{i}")]
        prev, shape = f"lif{i}", (cout, *hw)
    nodes["flatten"] = nir.Flatten(input_type={"input": np.array(shape)}, start_dim=0, end_dim=-1)
    edges.append((prev, "flatten"))
    prev, width = "flatten", int(np.prod(shape))
    for j, out in enumerate(dense):
        w = rng.normal(0, weight_gain * 2 / np.sqrt(width), (out, width))
        nodes[f"fc{j}"] = nir.Affine(weight=w, bias=rng.normal(0, bias_std, out))
        nodes[f"lif_fc{j}"] = _lif_or_if((out,), tau_sj, dt)
        edges += [(prev, f"fc{j}"), (f"fc{j}", f"lif_fc{j}")]
        prev, width = f"lif_fc{j}", out
    nodes["output"] = nir.Output(output_type={"output": np.array([width])})
    edges.append((prev, "output"))
    return nir.NIRGraph(nodes=nodes, edges=edges, metadata={"dt": dt, "timesteps": timesteps,
                                                             "vote_size": vote_size, "input_encoding": "binary",
                                                             "source": "hw_targets.loihi.synthetic"})


def random_spikes(seed: int, n: int, timesteps: int, shape: tuple[int, ...], rate: float = 0.2) -> np.ndarray:
    """Binary spikes uint8 [N, T, *shape]."""
    rng = np.random.default_rng(seed)
    return (rng.random((n, timesteps, *shape)) < rate).astype(np.uint8)


def lava_dl_network(seed: int = 0, input_shape: tuple[int, int, int] = (2, 144, 128),
                    channels: tuple[int, ...] = (16, 32, 32, 64, 64), dense: tuple[int, ...] = (128, 2),
                    current_decay: float = 0.25, voltage_decay: float = 0.03, threshold: float = 1.25,
                    weight_gain: float = 0.7) -> QNetwork:
    """3x3 stride-2 padding-1 convolutions, then dense layers, of CUBA neurons as lava-dl exports them.

    netx reads du = iDecay - 1 and dv = vDecay with iDecay = 4096 current_decay, vDecay = 4096 voltage_decay.
    Weights are zero-mean, `weight_gain` x 2.5 (conv) or x 4 (dense) float units / sqrt(fan-in).
    """
    rng = np.random.default_rng(seed)
    neuron = {"du": int(round(4096 * current_decay)) - 1, "dv": int(round(4096 * voltage_decay)),
              "vth": int(round(threshold * 64))}

    def mantissas(std: float, shape: tuple[int, ...]) -> np.ndarray:
        return np.clip(2 * np.round(rng.normal(0.0, 64 * std / 2, shape)), -256, 254).astype(np.int64)

    layers, shape = [], tuple(input_shape)
    for i, cout in enumerate(channels):
        hw = conv_output_size(shape[1:], (3, 3), (2, 2), (1, 1), (1, 1))
        layers.append(QLayer(name=f"conv{i}", neuron_name=f"cuba{i}", kind="conv", input_shape=shape,
                             output_shape=(cout, *hw), weight=mantissas(weight_gain * 2.5 / np.sqrt(shape[0] * 9),
                                                                        (cout, shape[0], 3, 3)),
                             stride=(2, 2), padding=(1, 1), **neuron))
        shape = (cout, *hw)
    width = int(np.prod(shape))
    for j, out in enumerate(dense):
        layers.append(QLayer(name=f"fc{j}", neuron_name=f"cuba_fc{j}", kind="dense", input_shape=(width,),
                             output_shape=(out,), weight=mantissas(weight_gain * 4 / np.sqrt(width), (out, width)),
                             **neuron))
        width = out
    return QNetwork(layers=layers, input_shape=tuple(input_shape))
