"""Light training augmentation, as the paper's: a random crop resized back to full size.

One crop per sample, the same for all of its frames (both observations and every time bin),
so the change between the observations is not disturbed. Binary (spike) input is resampled
with nearest neighbour so it stays binary.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def random_crop_resize(x: torch.Tensor, generator: torch.Generator, min_scale: float = 0.8,
                       binary: bool = False) -> torch.Tensor:
    """[N, T, C, H, W] -> same shape: each sample zoomed into a random box of side in [min_scale, 1]."""
    n, t, c, h, w = x.shape
    scale = min_scale + (1.0 - min_scale) * torch.rand(n, generator=generator)
    # In affine_grid's [-1, 1] coordinates a box of side `scale` may be shifted by up to 1 - scale.
    shift = (torch.rand(n, 2, generator=generator) * 2.0 - 1.0) * (1.0 - scale)[:, None]
    theta = torch.zeros(n, 2, 3)
    theta[:, 0, 0] = scale
    theta[:, 1, 1] = scale
    theta[:, :, 2] = shift
    grid = F.affine_grid(theta, [n, t * c, h, w], align_corners=False)
    out = F.grid_sample(x.reshape(n, t * c, h, w), grid, mode="nearest" if binary else "bilinear",
                        padding_mode="border", align_corners=False)
    return out.reshape(n, t, c, h, w)
