"""The unmapped integer graph: a chain of TrueNorth-ready layers, before any core is chosen.

Each `IntLayer` is one synaptic operation followed by one neuron population. Inputs and outputs
are flattened in C-order ([C, H, W] -> C*H*W). Neuron j computes per tick

    V_j += weight_j * sum_i signs[j, i] * s_i  +  bias_j        (bias fed by an always-on axon)

then thresholds and resets as `neuron.step` with `params`. `signs` is a ternary sparse matrix
[n_out, n_in] in {-1, 0, +1}; `weight` (>= 1) and `bias` are 9-bit signed integers.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from hw_targets.truenorth.neuron import NeuronParams


@dataclass
class IntLayer:
    name: str                      # NIR node of the synaptic operation
    neuron_node: str               # NIR node of the neuron population
    kind: str                      # "conv" or "dense"
    in_shape: tuple[int, ...]
    out_shape: tuple[int, ...]
    signs: sp.csr_matrix           # int8 [n_out, n_in]
    weight: np.ndarray             # int64 [n_out], magnitude of the +/- axon-type weights
    bias: np.ndarray               # int64 [n_out], weight of the bias axon type
    params: NeuronParams
    geometry: dict = field(default_factory=dict)   # conv: groups, kernel, stride, padding, dilation
    quant: dict = field(default_factory=dict)      # how the float layer became integers

    @property
    def n_in(self) -> int:
        return int(np.prod(self.in_shape))

    @property
    def n_out(self) -> int:
        return int(np.prod(self.out_shape))

    @property
    def has_bias(self) -> bool:
        return bool(np.any(self.bias != 0))

    def fan_in(self) -> np.ndarray:
        """Inputs each neuron needs (nonzero ternary weights), int [n_out]."""
        return np.diff(self.signs.indptr)


@dataclass
class IntGraph:
    layers: list[IntLayer]
    input_shape: tuple[int, ...]
    timesteps: int
    vote_size: int
    metadata: dict = field(default_factory=dict)


def conv_connectivity(in_shape: tuple[int, int, int], kernel_shape: tuple[int, int, int, int],
                      stride: tuple[int, int], padding: tuple[int, int], dilation: tuple[int, int],
                      groups: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, int, int]]:
    """Synapses of a 2-D convolution on flattened [C, H, W] arrays.

    Returns (rows = output index, cols = input index, kernel flat index into
    weight[Cout, Cin/groups, kh, kw], output shape). Padded positions have no synapse.
    """
    cin, h, w = in_shape
    cout, cin_g, kh, kw = kernel_shape
    oh = (h + 2 * padding[0] - dilation[0] * (kh - 1) - 1) // stride[0] + 1
    ow = (w + 2 * padding[1] - dilation[1] * (kw - 1) - 1) // stride[1] + 1
    cout_g = cout // groups
    co, oy, ox, cl, ky, kx = np.meshgrid(np.arange(cout), np.arange(oh), np.arange(ow), np.arange(cin_g),
                                         np.arange(kh), np.arange(kw), indexing="ij", sparse=True)
    iy = oy * stride[0] - padding[0] + ky * dilation[0]
    ix = ox * stride[1] - padding[1] + kx * dilation[1]
    ci = (co // cout_g) * cin_g + cl
    shape = (cout, oh, ow, cin_g, kh, kw)
    valid = np.broadcast_to((iy >= 0) & (iy < h) & (ix >= 0) & (ix < w), shape)
    rows = np.broadcast_to((co * oh + oy) * ow + ox, shape)[valid]
    cols = np.broadcast_to((ci * h + iy) * w + ix, shape)[valid]
    kidx = np.broadcast_to(((co * cin_g + cl) * kh + ky) * kw + kx, shape)[valid]
    return rows.astype(np.int64), cols.astype(np.int64), kidx.astype(np.int64), (cout, oh, ow)
