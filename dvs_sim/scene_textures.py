"""Procedural noise for the scene's textures (leaves, bark, asphalt, clouds) and a counter hash.

Value noise is a random lattice upsampled with smoothstep-weighted linear interpolation, done as
two small matrix products (rows, then columns), so a full-image octave costs a few milliseconds.
"""

from __future__ import annotations

import numpy as np


def _interp_matrix(n: int, cells: int) -> np.ndarray:
    """[n, cells + 1] weights that interpolate a lattice of cells + 1 knots onto n samples."""
    pos = (np.arange(n) + 0.5) / n * cells
    i0 = np.minimum(np.floor(pos).astype(np.intp), cells - 1)
    w = pos - i0
    w = w * w * (3.0 - 2.0 * w)          # smoothstep hides the lattice
    m = np.zeros((n, cells + 1), dtype=np.float32)
    m[np.arange(n), i0] = 1.0 - w
    m[np.arange(n), i0 + 1] = w
    return m


def value_noise(rng: np.random.Generator, height: int, width: int,
                cells_y: int, cells_x: int) -> np.ndarray:
    """float32 [height, width] in [0, 1]: one octave with cells_y x cells_x lattice cells."""
    cells_y, cells_x = max(int(cells_y), 1), max(int(cells_x), 1)
    lattice = rng.random((cells_y + 1, cells_x + 1), dtype=np.float32)
    return _interp_matrix(height, cells_y) @ lattice @ _interp_matrix(width, cells_x).T


def fractal_noise(rng: np.random.Generator, height: int, width: int, cells: float,
                  octaves: int = 4, persistence: float = 0.5, aspect: float = 1.0) -> np.ndarray:
    """float32 [height, width] in [0, 1]: octaves of value noise, finest cell = cells * 2**(octaves-1).

    `cells` is the lattice count across the width of the coarsest octave; `aspect` stretches the
    cells horizontally (> 1 gives wider blobs, as clouds are).
    """
    total = np.zeros((height, width), dtype=np.float32)
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        cx = cells * 2 ** o / aspect
        cy = cells * 2 ** o * height / width
        total += amp * value_noise(rng, height, width, np.ceil(cy), np.ceil(cx))
        norm += amp
        amp *= persistence
    total /= norm
    lo, hi = float(total.min()), float(total.max())
    return (total - lo) / max(hi - lo, 1e-6)


def hash_uniform(keys: np.ndarray, salt: int) -> np.ndarray:
    """float64 in [0, 1) from integer keys: a splitmix64 counter hash, the same on every machine."""
    with np.errstate(over="ignore"):
        z = keys.astype(np.uint64) + np.uint64(salt) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) / float(1 << 53)
