"""The compiled convolution connectivity equals the numpy one, synapse for synapse."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from hw_targets import geometry_kernels
from hw_targets.geometry import conv_output_size, conv_synapses

pytestmark = pytest.mark.skipif(not geometry_kernels.available(), reason="numba not importable")

CASES = [  # (C_in, H, W), C_out, kernel, stride, padding, dilation, groups
    ((2, 9, 11), 6, (3, 3), (2, 1), (1, 0), (1, 2), 2),
    ((4, 8, 7), 8, (2, 3), (1, 2), (0, 1), (1, 1), 1),
    ((3, 5, 5), 3, (5, 5), (3, 3), (2, 2), (1, 1), 3),
    ((2, 16, 12), 4, (3, 3), (2, 2), (1, 1), (2, 1), 1),
    ((1, 1, 1), 2, (1, 1), (1, 1), (0, 0), (1, 1), 1),
]


def _numpy_csr(in_shape, weight, stride, padding, dilation, groups) -> sp.csr_matrix:
    out, inp, kernel, out_shape = conv_synapses(in_shape, weight.shape, stride, padding, dilation, groups)
    keep = weight.reshape(-1)[kernel] != 0
    n_in, n_out = int(np.prod(in_shape)), int(np.prod(out_shape))
    return sp.csr_matrix((np.ones(int(keep.sum()), np.int32), (inp[keep], out[keep])), shape=(n_in, n_out))


@pytest.mark.parametrize("case", CASES)
def test_conv_rows_equal_the_numpy_synapse_list(case):
    in_shape, cout, kernel, stride, padding, dilation, groups = case
    rng = np.random.default_rng(sum(in_shape) + cout)
    weight = rng.integers(-2, 3, (cout, in_shape[0] // groups, *kernel))       # zeros among them
    out_hw = conv_output_size(in_shape[1:], kernel, stride, padding, dilation)
    indptr, indices = geometry_kernels.conv_rows(in_shape, weight, stride, padding, dilation, groups, out_hw)
    want = _numpy_csr(in_shape, weight, stride, padding, dilation, groups)
    assert np.array_equal(indptr, want.indptr) and np.array_equal(indices, want.indices)
    assert all(np.all(np.diff(indices[a:b]) > 0) for a, b in zip(indptr[:-1], indptr[1:]))   # ascending rows


def test_loihi_mapping_is_the_same_on_both_paths(monkeypatch):
    from hw_targets.loihi import synthetic
    from hw_targets.loihi.mapping import connectivity, map_network

    net = synthetic.lava_dl_network(0)
    compiled = [connectivity(layer) for layer in net.layers]
    chosen = map_network(net).group_sizes
    monkeypatch.setenv("SNN_DEPLOY_ENGINE", "numpy")
    assert not geometry_kernels.available()
    for layer, fast in zip(net.layers, compiled):
        slow = connectivity(layer)
        assert (fast != slow).nnz == 0 and np.array_equal(fast.indptr, slow.indptr), layer.name
    assert map_network(net).group_sizes == chosen
