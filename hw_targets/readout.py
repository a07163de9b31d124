"""The vote readout every target applies to the output spikes of a NIR graph (numpy only).

The graph ends at the last LIF layer with `n_classes * vote_size` neurons; neurons
[c * vote_size, (c + 1) * vote_size) vote for class c (0 = stop, 1 = drive). This mirrors
`toolchain.models.snn.vote_rates`, so a target's decision equals the torch model's.

Decision rule: the class with the most output spikes (summed over its group and over the
readout's timesteps) wins; a tie goes to the lower class index (class 0, "stop"), which is
also what `torch.argmax` / `numpy.argmax` return on the model's rates. Comparing integer spike
counts rather than float rates makes the rule exact: rates are counts divided by the same
positive number for every class.
"""

from __future__ import annotations

import numpy as np

READOUTS = ("all", "last")


def _check(spikes: np.ndarray, vote_size: int, n_classes: int, readout: str) -> np.ndarray:
    spikes = np.asarray(spikes)
    if readout not in READOUTS:
        raise ValueError(f"unknown readout {readout!r}; choose one of {', '.join(READOUTS)}")
    if spikes.ndim != 3:
        raise ValueError(f"output spikes must be [T, N, neurons], got shape {list(spikes.shape)}")
    if vote_size < 1 or spikes.shape[2] != n_classes * vote_size:
        raise ValueError(f"output has {spikes.shape[2]} neurons, expected {n_classes} classes x "
                         f"vote_size {vote_size} = {n_classes * vote_size}")
    return spikes if readout == "all" else spikes[-1:]


def vote_counts(spikes: np.ndarray, vote_size: int, n_classes: int = 2, readout: str = "all") -> np.ndarray:
    """Spike counts per class, int64 [N, n_classes], from output spikes [T, N, n_classes * vote_size].

    Multi-spike outputs (counts > 1 per step) are summed as they are.
    """
    chosen = _check(spikes, vote_size, n_classes, readout)
    per_neuron = np.rint(chosen).astype(np.int64).sum(axis=0)          # [N, neurons]
    return per_neuron.reshape(per_neuron.shape[0], n_classes, vote_size).sum(axis=-1)


def vote_rates(spikes: np.ndarray, vote_size: int, n_classes: int = 2, readout: str = "all") -> np.ndarray:
    """Class firing rates float64 [N, n_classes]: mean over the readout's steps and the group."""
    chosen = _check(spikes, vote_size, n_classes, readout)
    counts = vote_counts(spikes, vote_size, n_classes, readout)
    return counts / float(chosen.shape[0] * vote_size)


def decide(spikes: np.ndarray, vote_size: int, n_classes: int = 2, readout: str = "all") -> np.ndarray:
    """Predicted class int64 [N]: most spikes wins, ties go to the lower class index."""
    return np.argmax(vote_counts(spikes, vote_size, n_classes, readout), axis=1).astype(np.int64)
