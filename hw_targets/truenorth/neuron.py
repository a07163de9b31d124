"""The TrueNorth neuron of Cassidy et al. (IJCNN 2013), vectorised over [N, neurons].

Per tick, in this order (all integers):
1. integrate: V += sum over active synapses of weight[type(axon)] (deterministic), or, for a
   neuron in stochastic-synapse mode, sign(w) * Bernoulli(|w| / 256) per active synapse;
2. leak: V += Omega * lambda, Omega = 1, or sign(V) when leak reversal is on (leak towards 0);
   in stochastic-leak mode the step is sign(lambda) * Bernoulli(|lambda| / 256);
3. threshold: eta = rand & mask (mask 0: deterministic); spike if V >= alpha + eta;
4. reset on a spike: normal (V = R), linear (V -= alpha + eta) or none (V unchanged);
   negative threshold: if V < -(beta + eta'), with kappa = 1 V saturates at -beta, with
   kappa = 0 it resets (normal: -R, linear: V + beta + eta', none: unchanged);
5. V is held in the potential's bit width (saturating).
The random draws come from one `numpy.random.Generator` the caller seeds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RESET_NORMAL, RESET_LINEAR, RESET_NONE = 0, 1, 2
RESET_MODES = {"normal": RESET_NORMAL, "linear": RESET_LINEAR, "none": RESET_NONE}


@dataclass(frozen=True)
class NeuronParams:
    """Per-neuron parameters, each an int array [neurons] (bools for flags)."""

    threshold: np.ndarray          # alpha, unsigned threshold_bits
    neg_threshold: np.ndarray      # beta >= 0 (V is bounded below by -beta)
    leak: np.ndarray               # lambda, signed leak_bits
    reset_value: np.ndarray        # R
    reset_mode: np.ndarray         # RESET_NORMAL / RESET_LINEAR / RESET_NONE
    kappa: np.ndarray              # True: saturate at -beta; False: reset below -beta
    leak_reversal: np.ndarray      # True: leak drives V towards 0
    stochastic_leak: np.ndarray    # True: leak applied as Bernoulli(|lambda|/256) steps
    threshold_mask: np.ndarray     # random threshold mask M (0 = deterministic)

    @property
    def size(self) -> int:
        return int(self.threshold.shape[0])

    @classmethod
    def deterministic(cls, threshold, reset_value=0, reset_mode=RESET_NORMAL, leak=0,
                      neg_threshold=2 ** 18 - 1, kappa=True, size: int | None = None) -> "NeuronParams":
        """Parameters of plain deterministic neurons; scalars broadcast to `size`."""
        n = size if size is not None else int(np.size(threshold))

        def arr(value, dtype=np.int64):
            return np.broadcast_to(np.asarray(value, dtype=dtype), (n,)).copy()
        return cls(threshold=arr(threshold), neg_threshold=arr(neg_threshold), leak=arr(leak),
                   reset_value=arr(reset_value), reset_mode=arr(reset_mode, np.int8),
                   kappa=arr(kappa, bool), leak_reversal=arr(False, bool),
                   stochastic_leak=arr(False, bool), threshold_mask=arr(0))

    def take(self, index: np.ndarray) -> "NeuronParams":
        return NeuronParams(**{k: getattr(self, k)[index] for k in self.__dataclass_fields__})

    @staticmethod
    def concat(parts: list["NeuronParams"]) -> "NeuronParams":
        return NeuronParams(**{k: np.concatenate([getattr(p, k) for p in parts])
                               for k in NeuronParams.__dataclass_fields__})


def stochastic_synaptic_input(counts_by_type: np.ndarray, weights: np.ndarray,
                              rng: np.random.Generator) -> np.ndarray:
    """Stochastic-synapse integration [N, neurons] from active-synapse counts [N, neurons, types].

    Each active synapse of type k adds sign(w_k) with probability |w_k| / 256 (C13);
    weights is [neurons, types]. The sum of Bernoulli draws is drawn as one binomial.
    """
    p = np.minimum(np.abs(weights), 256) / 256.0
    hits = rng.binomial(counts_by_type.astype(np.int64), np.broadcast_to(p, counts_by_type.shape))
    return (hits * np.sign(weights)[None]).sum(axis=-1)


def step(v: np.ndarray, synaptic_input: np.ndarray, params: NeuronParams,
         potential_bits: int = 20, rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One tick: (V [N, neurons] int, integrated input [N, neurons]) -> (new V, spikes bool).

    `synaptic_input` is step 1's sum (deterministic crossbar sum or `stochastic_synaptic_input`).
    `rng` is needed only when a neuron has a stochastic leak or a threshold mask. Branches
    skip the work of modes no neuron uses; the result is the same as the full rule.
    """
    v = v + np.asarray(synaptic_input, dtype=v.dtype if v.dtype.kind == "i" else np.int64)
    leak = params.leak
    if params.stochastic_leak.any():
        if rng is None:
            raise ValueError("stochastic leak needs a seeded numpy Generator (rng)")
        draw = rng.random(v.shape) < (np.abs(leak) / 256.0)
        leak = np.where(params.stochastic_leak, np.sign(leak) * draw, leak)
    if np.any(leak):
        v += (np.where(params.leak_reversal, np.sign(v), 1) * leak).astype(v.dtype) \
            if params.leak_reversal.any() else np.broadcast_to(leak, v.shape).astype(v.dtype)

    if params.threshold_mask.any():
        if rng is None:
            raise ValueError("a random threshold mask needs a seeded numpy Generator (rng)")
        eta = rng.integers(0, 2 ** 18, size=v.shape) & params.threshold_mask
    else:
        eta = 0
    alpha = params.threshold + eta
    spikes = v >= alpha
    mode = params.reset_mode
    if isinstance(eta, int) and not np.any(mode != RESET_NORMAL):
        np.copyto(v, np.broadcast_to(params.reset_value, v.shape).astype(v.dtype), where=spikes)
    else:
        fired = np.where(mode == RESET_NORMAL, params.reset_value,
                         np.where(mode == RESET_LINEAR, v - alpha, v))
        v = np.where(spikes, fired, v).astype(v.dtype)

    beta = params.neg_threshold + eta
    below = v < -beta
    if below.any():
        below_reset = np.where(mode == RESET_NORMAL, -params.reset_value,
                               np.where(mode == RESET_LINEAR, v + beta, v))
        v = np.where(below, np.where(params.kappa, -params.neg_threshold, below_reset), v).astype(v.dtype)

    low, high = -(2 ** (potential_bits - 1)), 2 ** (potential_bits - 1) - 1
    np.clip(v, low, high, out=v)
    return v, spikes
