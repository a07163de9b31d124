"""Memoryless TrueNorth neurons whose threshold lies beyond what their inputs can reach (issue 12:
a trained snn-truenorth had a neuron needing 2,682 where the leak plus a bias weight hold 510, and
its export was refused). Such a neuron never (or always) fires, so the chip holds it exactly."""

import numpy as np
import pytest

from hw_targets.errors import TargetError
from hw_targets.truenorth.chip import DEFAULT_CHIP
from hw_targets.truenorth.quantize import _memoryless_params


def fires(offset_or_params, axon, sums):
    leak = np.asarray(offset_or_params.leak).reshape(-1, 1)
    return sums[None, :] + leak + axon.reshape(-1, 1) >= 1


@pytest.mark.parametrize("thr, bias", [(2682, 0), (0, 3000), (300, -400), (5, 2), (120, 0)])
def test_out_of_reach_thresholds_decide_every_input_sum_as_the_source(thr, bias):
    reach_up, reach_down = np.array([100]), np.array([30])
    params, axon = _memoryless_params(np.array([thr]), np.array([bias]), DEFAULT_CHIP, "if", reach_up, reach_down)
    sums = np.arange(-30, 101)
    want = sums + (bias - thr + 1) >= 1
    assert np.array_equal(fires(params, axon, sums)[0], want)


def test_a_threshold_within_reach_but_beyond_the_chip_is_still_refused_with_the_numbers():
    with pytest.raises(TargetError, match="threshold minus bias 2000"):
        _memoryless_params(np.array([2000]), np.array([0]), DEFAULT_CHIP, "if2", np.array([2500]), np.array([0]))
