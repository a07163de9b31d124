"""Procedural noise for the scene's textures (leaves, bark, asphalt, clouds) and a counter hash.

Value noise is a random lattice upsampled with smoothstep-weighted linear interpolation, done as
two gathers (rows, then columns), so a full-image octave costs about a millisecond.
"""

from __future__ import annotations

import numpy as np


def _interp_index(n: int, cells: int) -> tuple[np.ndarray, np.ndarray]:
    """Left knot index and smoothstep weight of each of n samples over cells lattice cells."""
    pos = (np.arange(n) + 0.5) / n * cells
    i0 = np.minimum(np.floor(pos).astype(np.intp), cells - 1)
    w = pos - i0
    return i0, (w * w * (3.0 - 2.0 * w)).astype(np.float32)   # smoothstep hides the lattice


def value_noise(rng: np.random.Generator, height: int, width: int,
                cells_y: int, cells_x: int, periodic: bool = False) -> np.ndarray:
    """float32 [height, width] in [0, 1]: one octave with cells_y x cells_x lattice cells.

    periodic=True makes the result tile seamlessly (textures sampled modulo their size).
    """
    cells_y, cells_x = max(int(cells_y), 1), max(int(cells_x), 1)
    lattice = rng.random((cells_y + 1, cells_x + 1), dtype=np.float32)
    if periodic:
        lattice[-1, :] = lattice[0, :]
        lattice[:, -1] = lattice[:, 0]
    iy, wy = _interp_index(height, cells_y)
    ix, wx = _interp_index(width, cells_x)
    rows = lattice[iy] * (1 - wy)[:, None] + lattice[iy + 1] * wy[:, None]
    return rows[:, ix] * (1 - wx)[None, :] + rows[:, ix + 1] * wx[None, :]


def fractal_noise(rng: np.random.Generator, height: int, width: int, cells: float,
                  octaves: int = 4, persistence: float = 0.5, aspect: float = 1.0,
                  periodic: bool = False) -> np.ndarray:
    """float32 [height, width] in [0, 1]: octaves of value noise, finest cell = cells * 2**(octaves-1).

    `cells` is the lattice count across the width of the coarsest octave; `aspect` stretches the
    cells horizontally (> 1 gives wider blobs, as clouds are).
    """
    total = np.zeros((height, width), dtype=np.float32)
    amp, norm = 1.0, 0.0
    for o in range(octaves):
        cx = cells * 2 ** o / aspect
        cy = cells * 2 ** o * height / width
        total += amp * value_noise(rng, height, width, np.ceil(cy), np.ceil(cx), periodic)
        norm += amp
        amp *= persistence
    total /= norm
    lo, hi = float(total.min()), float(total.max())
    return (total - lo) / max(hi - lo, 1e-6)


def sample_wrapped(tex: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear lookup of a tileable texture [h, w] at texel coordinates (u across, v down)."""
    h, w = tex.shape
    u0, v0 = np.floor(u), np.floor(v)
    fu, fv = (u - u0).astype(np.float32), (v - v0).astype(np.float32)
    x0, y0 = u0.astype(np.intp) % w, v0.astype(np.intp) % h
    x1, y1 = (x0 + 1) % w, (y0 + 1) % h
    top = tex[y0, x0] + fu * (tex[y0, x1] - tex[y0, x0])
    bottom = tex[y1, x0] + fu * (tex[y1, x1] - tex[y1, x0])
    return top + fv * (bottom - top)


def hash_uniform(keys: np.ndarray, salt: int) -> np.ndarray:
    """float64 in [0, 1) from integer keys: a splitmix64 counter hash, the same on every machine."""
    with np.errstate(over="ignore"):
        z = keys.astype(np.uint64) + np.uint64(salt) * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) / float(1 << 53)
