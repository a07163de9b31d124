"""Anti-aliased shape masks and depth-tested painting for the scene renderer.

Images are float32 [H, W, 3] display RGB in [0, 1]; depth maps float32 [H, W] in metres
(inf = sky). A shape is a `Patch`: the integer bounding box it touches and its coverage
(float32 [h, w] in [0, 1]) inside that box. Coverage is fractional at the edges, so a shape
moving by a fraction of a pixel changes the image smoothly, as a real camera integrates it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class Patch:
    y0: int
    x0: int
    cov: np.ndarray          # float32 [h, w]

    @property
    def slices(self) -> tuple[slice, slice]:
        h, w = self.cov.shape
        return slice(self.y0, self.y0 + h), slice(self.x0, self.x0 + w)


def _box(x0: float, y0: float, x1: float, y1: float, width: int, height: int):
    ix0, iy0 = max(math.floor(x0), 0), max(math.floor(y0), 0)
    ix1, iy1 = min(math.ceil(x1), width), min(math.ceil(y1), height)
    if ix1 <= ix0 or iy1 <= iy0:
        return None
    return ix0, iy0, ix1, iy1


def _unit(a: np.ndarray) -> np.ndarray:
    # np.clip's Python wrapper costs more than the work on these small patches
    return np.minimum(np.maximum(a, 0.0), 1.0)


def rect(x0: float, y0: float, x1: float, y1: float, width: int, height: int) -> Patch | None:
    """Axis-aligned rectangle [x0, x1) x [y0, y1) in pixel units (pixel i spans [i, i + 1))."""
    b = _box(x0, y0, x1, y1, width, height)
    if b is None:
        return None
    ix0, iy0, ix1, iy1 = b
    xs = np.arange(ix0, ix1, dtype=np.float32)
    ys = np.arange(iy0, iy1, dtype=np.float32)
    cx = _unit(np.minimum(xs + 1, x1) - np.maximum(xs, x0))
    cy = _unit(np.minimum(ys + 1, y1) - np.maximum(ys, y0))
    return Patch(iy0, ix0, (cy[:, None] * cx[None, :]).astype(np.float32))


def ellipse(cx: float, cy: float, rx: float, ry: float, width: int, height: int) -> Patch | None:
    rx, ry = max(rx, 0.3), max(ry, 0.3)
    b = _box(cx - rx - 1, cy - ry - 1, cx + rx + 1, cy + ry + 1, width, height)
    if b is None:
        return None
    ix0, iy0, ix1, iy1 = b
    xs = (np.arange(ix0, ix1, dtype=np.float32) + (0.5 - cx)) * (1.0 / rx)
    ys = (np.arange(iy0, iy1, dtype=np.float32) + (0.5 - cy)) * (1.0 / ry)
    d = np.sqrt(ys[:, None] ** 2 + xs[None, :] ** 2)
    cov = _unit((1.0 - d) * min(rx, ry) + 0.5)
    return Patch(iy0, ix0, cov.astype(np.float32, copy=False))


def polygon(points: list[tuple[float, float]], width: int, height: int) -> Patch | None:
    """Convex polygon, vertices (x, y) in either winding order."""
    pts = [(float(x), float(y)) for x, y in points]
    xs_, ys_ = [q[0] for q in pts], [q[1] for q in pts]
    b = _box(min(xs_), min(ys_), max(xs_), max(ys_), width, height)
    if b is None:
        return None
    ix0, iy0, ix1, iy1 = b
    px = np.arange(ix0, ix1, dtype=np.float32)[None, :] + 0.5
    py = np.arange(iy0, iy1, dtype=np.float32)[:, None] + 0.5
    nxt = pts[1:] + pts[:1]
    area = sum(ax * by - bx * ay for (ax, ay), (bx, by) in zip(pts, nxt))
    sign = 1.0 if area > 0 else -1.0
    dist = None
    for (ax, ay), (bx, by) in zip(pts, nxt):
        ex, ey = bx - ax, by - ay
        norm = math.hypot(ex, ey)
        if norm < 1e-9:
            continue
        # signed distance to the edge line, positive inside
        a, b_ = sign * ex / norm, -sign * ey / norm
        d = (py * a + (-ay * a - ax * b_)) + px * b_
        dist = d if dist is None else np.minimum(dist, d)
    if dist is None:
        return None
    return Patch(iy0, ix0, _unit(dist + 0.5).astype(np.float32, copy=False))


def paint(img: np.ndarray, patch: Patch | None, colour, alpha: float | np.ndarray = 1.0,
          depth: np.ndarray | None = None, z: float | np.ndarray | None = None,
          write_depth: bool = False) -> None:
    """Blend `colour` ((3,) or [h, w, 3]) over img where the patch covers it.

    With `depth` and `z`, only pixels whose stored depth is farther than z are painted
    (hidden surfaces stay hidden); `write_depth` records z where coverage is over one half.
    """
    if patch is None:
        return
    sy, sx = patch.slices
    a = patch.cov * alpha
    if depth is not None and z is not None:
        visible = depth[sy, sx] > z
        a = a * visible
        if write_depth:
            d = depth[sy, sx]
            np.copyto(d, np.broadcast_to(np.asarray(z, dtype=np.float32), d.shape),
                      where=visible & (patch.cov > 0.5))
    a3 = a[..., None]
    region = img[sy, sx]
    region += a3 * (np.asarray(colour, dtype=np.float32) - region)


def add_glow(img: np.ndarray, cx: float, cy: float, sigma: float, colour, gain: float,
             reach: float = 3.0, sigma_y: float | None = None) -> None:
    """Additive Gaussian halo (light scattered in the lens and the air) around (cx, cy).

    `sigma_y` (default `sigma`) stretches it vertically, as a light's streak on a wet road.
    """
    h, w = img.shape[:2]
    sig_y = sigma if sigma_y is None else sigma_y
    b = _box(cx - reach * sigma, cy - reach * sig_y, cx + reach * sigma, cy + reach * sig_y, w, h)
    if b is None or gain <= 0:
        return
    ix0, iy0, ix1, iy1 = b
    xs = (np.arange(ix0, ix1, dtype=np.float32) + 0.5 - cx) / sigma
    ys = (np.arange(iy0, iy1, dtype=np.float32) + 0.5 - cy) / sig_y
    g = np.exp(-0.5 * ys[:, None] ** 2) * np.exp(-0.5 * xs[None, :] ** 2)
    img[iy0:iy1, ix0:ix1] += (gain * g)[..., None] * np.asarray(colour, dtype=np.float32)
