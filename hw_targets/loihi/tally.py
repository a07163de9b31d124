"""What a counter asks of a Loihi run, per layer, and the per-step sums a run hands back.

A counter (hw_targets.loihi.cost) states per layer a `Tally`: a row of integers added for every
input spike (synapses reached per core, messages and hops of its routes) and a group (its core)
for every neuron. Either simulator sums them per step and sample into `LayerTotals`: the numpy
reference from the layer's activity arrays (`reference_totals`), the compiled path while it runs
(hw_targets.loihi.fast). Both give the same integers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from hw_targets.loihi.simulator import LayerActivity


@dataclass(frozen=True)
class Tally:
    inputs: sp.csr_matrix          # int64 [n_in, J]: added per input spike, at the step it is sent
    groups: np.ndarray             # int64 [n_out]: group (core) of every neuron, 0..G-1
    group_sizes: np.ndarray        # int64 [G]: neurons per group

    @classmethod
    def build(cls, inputs: sp.spmatrix, groups: np.ndarray) -> Tally:
        groups = np.asarray(groups, np.int64)
        inputs = sp.csr_matrix(inputs, dtype=np.int64)
        inputs.sort_indices()
        return cls(inputs, groups, np.bincount(groups).astype(np.int64))


@dataclass
class LayerTotals:
    """Per step and sample: `inputs` int64 [S, N, J] (the tally's columns), `active` and `spikes`
    int64 [S, N, G] (neurons with work to do, spikes sent, per group)."""

    inputs: np.ndarray
    active: np.ndarray
    spikes: np.ndarray

    @classmethod
    def zeros(cls, steps: int, n: int, tally: Tally) -> LayerTotals:
        groups = tally.group_sizes.size
        return cls(np.zeros((steps, n, tally.inputs.shape[1]), np.int64), np.zeros((steps, n, groups), np.int64),
                   np.zeros((steps, n, groups), np.int64))


def _group_sums(flags: np.ndarray, tally: Tally) -> np.ndarray:
    """Per step and sample, the True entries of flags bool [S, N, n] in each group: int64 [S, N, G]."""
    steps, n = flags.shape[:2]
    order = np.argsort(tally.groups, kind="stable")
    starts = np.concatenate([[0], np.cumsum(tally.group_sizes)[:-1]])
    counts = np.add.reduceat(flags.reshape(steps * n, -1)[:, order].view(np.uint8), starts, axis=1, dtype=np.int64)
    counts[:, tally.group_sizes == 0] = 0                  # reduceat gives the next element for empty groups
    return counts.reshape(steps, n, -1)


def reference_totals(tally: Tally, act: LayerActivity) -> LayerTotals:
    """The tally's sums from a layer's activity bool [S, N, n] (spikes in, active, spikes out)."""
    steps, n = act.spikes_out.shape[:2]
    # a graded (sigma-delta) message counts once, whatever its value: only where it is nonzero
    spikes_in = sp.csr_matrix(act.spikes_in.reshape(steps * n, -1) != 0, dtype=np.int64)
    inputs = np.asarray((spikes_in @ tally.inputs).toarray(), np.int64).reshape(steps, n, -1)
    return LayerTotals(inputs, _group_sums(act.active, tally), _group_sums(act.spikes_out != 0, tally))
