"""Why TrueNorth's first IF layer on sinabs_pool fires 339 spikes where Loihi fires 14 and Sinabs 134.

Not the neuron, threshold, reset or pool fold: a float run of the same binary-spike IF (reset to 0, no
floor) gives exactly Loihi's 14 with the graph's weights and exactly TrueNorth's 339 with the weights
TrueNorth ternarises them to (hw_targets.truenorth.quantize.ternarise: weights under 0.7 mean|w| dropped,
the rest +-alpha per output channel). The ternary weights drop 16 of 36 mostly negative weights, so the
net drive is far less negative and the layer fires more.
"""

from __future__ import annotations

from pathlib import Path

import nir
import numpy as np

from hw_targets.truenorth.quantize import ternarise

FIXTURES = Path(__file__).resolve().parent / "fixtures" / "nir"


def _conv3x3_pad1(x: np.ndarray, w: np.ndarray) -> np.ndarray:
    """x [T, N, C, H, W], w [O, C, 3, 3] -> [T, N, O, H, W], stride 1, padding 1."""
    h, wd = x.shape[-2:]
    xp = np.pad(x, ((0, 0), (0, 0), (0, 0), (1, 1), (1, 1)))
    return sum(np.einsum("oc,tnchw->tnohw", w[:, :, a, b], xp[..., a:a + h, b:b + wd])
               for a in range(3) for b in range(3))


def _binary_if_spikes(current: np.ndarray) -> int:
    v, total = np.zeros(current.shape[1:]), 0
    for step in current:
        v = v + step
        spikes = v >= 1.0
        v = np.where(spikes, 0.0, v)
        total += int(spikes.sum())
    return total


def test_truenorth_first_layer_excess_is_the_ternary_weights():
    graph = nir.read(FIXTURES / "sinabs_pool.nir")
    x = np.load(FIXTURES / "sinabs_pool.npz")["input"].astype(np.float64)
    w = np.asarray(graph.nodes["0"].weight, np.float64)
    tern, alpha, exact = ternarise(w)
    w_chip = tern.reshape(w.shape) * alpha[:, None, None, None]
    assert not exact.any()
    assert _binary_if_spikes(_conv3x3_pad1(x, w)) == 14            # Loihi's count (8-bit weights, exact here)
    assert _binary_if_spikes(_conv3x3_pad1(x, w_chip)) == 339      # TrueNorth's count in foreign_agreement
