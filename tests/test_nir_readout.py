"""The numpy vote readout decides exactly as the torch model does (ties go to class 0, stop)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from hw_targets.readout import decide, vote_counts, vote_rates
from toolchain.models.snn import vote_rates as torch_vote_rates


def torch_decision(rates: torch.Tensor) -> np.ndarray:
    """toolchain.evaluate.decide's rule for spiking models: drive iff rate_drive - rate_stop > 0."""
    return ((rates[:, 1] - rates[:, 0]) > 0).long().numpy()


@pytest.mark.parametrize("readout", ["all", "last"])
def test_readout_equals_torch_model_decision(readout):
    """Equal wherever the two classes' spike counts differ; at exact count ties the numpy rule
    says stop, while torch's float32 means can break the tie either way by rounding (counted)."""
    rng = np.random.default_rng(0)
    rounding_ties = 0
    for vote_size in (1, 3, 10):
        for rate in (0.05, 0.3, 0.7):
            spikes = (rng.random((5, 256, 2 * vote_size)) < rate).astype(np.float32)
            rates = torch_vote_rates(torch.from_numpy(spikes), vote_size, readout)
            assert np.allclose(vote_rates(spikes, vote_size, readout=readout), rates.numpy(), atol=1e-6)
            counts = vote_counts(spikes, vote_size, readout=readout)
            ours, theirs = decide(spikes, vote_size, readout=readout), torch_decision(rates)
            differ = counts[:, 0] != counts[:, 1]
            assert np.array_equal(ours[differ], theirs[differ])
            assert np.all(ours[~differ] == 0)
            rounding_ties += int((ours != theirs).sum())
            # a count-based torch readout (sum, then one division) agrees everywhere
            chosen = torch.from_numpy(spikes if readout == "all" else spikes[-1:])
            exact = chosen.sum(0).view(-1, 2, vote_size).sum(-1) / (chosen.shape[0] * vote_size)
            assert np.array_equal(ours, torch_decision(exact))
    print(f"[{readout}] decisions differing from torch's float means only at exact ties: {rounding_ties}")


def test_ties_go_to_stop_and_counts_are_integers():
    spikes = np.zeros((4, 3, 4), np.float32)           # vote_size 2
    spikes[:, 1, 0] = 1                                 # sample 1: stop group fires
    spikes[:, 2, 3] = 1                                 # sample 2: drive group fires
    assert decide(spikes, 2).tolist() == [0, 0, 1]      # sample 0: no spikes at all -> tie -> stop
    assert vote_counts(spikes, 2).dtype == np.int64
    assert vote_counts(spikes, 2).tolist() == [[0, 0], [4, 0], [0, 4]]


def test_readout_rejects_wrong_layouts():
    with pytest.raises(ValueError, match="expected 2 classes x vote_size 3"):
        decide(np.zeros((2, 1, 5)), 3)
    with pytest.raises(ValueError, match=r"\[T, N, neurons\]"):
        decide(np.zeros((2, 6)), 3)
    with pytest.raises(ValueError, match="unknown readout"):
        decide(np.zeros((2, 1, 6)), 3, readout="first")
