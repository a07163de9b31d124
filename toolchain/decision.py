"""Choosing a spiking classifier's decision margin on its training split.

The rule itself (drive iff drive spikes - stop spikes >= margin) lives in hw_targets.readout,
so that torch, the float reference and every hardware target apply the same one.

Why a margin at all: at T = 2 the first observation holds no evidence of the change, so the
best a rate-coded net can do at t = 1 is the class prior, "stop", for every sample. A drive
sample then ends with drive = stop = one step's worth of spikes, a tie, and "most spikes
wins" says stop: the net ranks drive above stop (ROC AUC well above 0.5) yet never says
drive. The margin moves the threshold to where the training samples separate, which only
the training split may decide (choosing it on a test split would overstate its accuracy).
"""

from __future__ import annotations

import numpy as np

from hw_targets.readout import DEFAULT_MARGIN


def calibrate_margin(labels: np.ndarray, difference: np.ndarray) -> int:
    """The integer margin with the highest training accuracy; the middle of the best ones.

    labels int [N] (0 stop, 1 drive); difference int [N] (drive - stop spike counts).
    Every margin between two neighbouring observed differences scores the same on the
    training samples; taking the middle of the best run keeps the threshold away from both
    classes' training samples. An even run rounds toward the default margin, and with no
    samples (or no spread) the default is kept.
    """
    labels = np.asarray(labels).astype(np.int64)
    difference = np.asarray(difference).astype(np.int64)
    if labels.shape != difference.shape or labels.ndim != 1:
        raise ValueError(f"labels {list(labels.shape)} and differences {list(difference.shape)} must be equal 1-D")
    if len(labels) == 0:
        return DEFAULT_MARGIN
    low, high = int(difference.min()), int(difference.max()) + 1
    candidates = np.arange(min(low, DEFAULT_MARGIN), max(high, DEFAULT_MARGIN) + 1)
    says_drive = difference[None, :] >= candidates[:, None]                    # [M, N]
    correct = (says_drive == (labels[None, :] == 1)).sum(axis=1)
    best = candidates[correct == correct.max()]
    middle = (len(best) - 1) / 2
    lower, upper = int(best[int(np.floor(middle))]), int(best[int(np.ceil(middle))])
    return lower if abs(lower - DEFAULT_MARGIN) <= abs(upper - DEFAULT_MARGIN) else upper
