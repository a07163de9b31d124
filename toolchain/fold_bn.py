"""Fold an eval-mode BatchNorm into the convolution before it (numpy in, numpy out).

BN(conv(x)) = gamma (W * x + b - mean) / sqrt(var + eps) + beta
            = (s W) * x + (s (b - mean) + beta),   s = gamma / sqrt(var + eps) per output channel.
Computed in float64 and returned as float32, so the folded layer differs from the torch
pair only by float32 rounding.
"""

from __future__ import annotations

import numpy as np


def fold_batchnorm(weight: np.ndarray, bias: np.ndarray | None, running_mean: np.ndarray,
                   running_var: np.ndarray, eps: float, gamma: np.ndarray | None = None,
                   beta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Folded (weight [C_out, ...], bias [C_out]) float32 of a conv followed by BN.

    gamma/beta None means a BN without affine parameters (gamma = 1, beta = 0).
    """
    weight = np.asarray(weight, np.float64)
    channels = weight.shape[0]
    mean = np.asarray(running_mean, np.float64).reshape(channels)
    var = np.asarray(running_var, np.float64).reshape(channels)
    gamma = np.ones(channels) if gamma is None else np.asarray(gamma, np.float64).reshape(channels)
    beta = np.zeros(channels) if beta is None else np.asarray(beta, np.float64).reshape(channels)
    bias = np.zeros(channels) if bias is None else np.asarray(bias, np.float64).reshape(channels)
    scale = gamma / np.sqrt(var + float(eps))
    folded_w = weight * scale.reshape((channels,) + (1,) * (weight.ndim - 1))
    folded_b = (bias - mean) * scale + beta
    return folded_w.astype(np.float32), folded_b.astype(np.float32)


def fold_torch_pair(conv, bn) -> tuple[np.ndarray, np.ndarray]:
    """Folded (weight, bias) of a torch Conv module followed by a BatchNorm module (eval stats)."""
    def arr(t):
        return None if t is None else t.detach().cpu().double().numpy()
    if bn.running_mean is None or bn.running_var is None:
        raise ValueError("BatchNorm without running statistics (track_running_stats=False) cannot be folded")
    return fold_batchnorm(arr(conv.weight), arr(conv.bias), arr(bn.running_mean), arr(bn.running_var),
                          bn.eps, arr(bn.weight) if bn.affine else None, arr(bn.bias) if bn.affine else None)
