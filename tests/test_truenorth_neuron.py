"""The Cassidy 2013 neuron against hand-computed traces (hw_targets.truenorth.neuron)."""

import numpy as np
import pytest

from hw_targets.truenorth import neuron
from hw_targets.truenorth.neuron import RESET_LINEAR, RESET_NONE, RESET_NORMAL, NeuronParams


def trace(params: NeuronParams, inputs, rng=None):
    v = np.zeros((1, 1), np.int64)
    vs, ss = [], []
    for x in inputs:
        v, s = neuron.step(v, np.array([[x]]), params, rng=rng)
        vs.append(int(v[0, 0]))
        ss.append(int(s[0, 0]))
    return vs, ss


@pytest.mark.parametrize("mode, v_expected, s_expected", [
    (RESET_NORMAL, [1, 2, 0, 2, 2, 0], [0, 0, 1, 0, 0, 1]),
    (RESET_LINEAR, [1, 2, 0, 2, 2, 4], [0, 0, 1, 0, 0, 1]),
    (RESET_NONE, [1, 2, 3, 5, 5, 10], [0, 0, 1, 1, 1, 1]),
])
def test_reset_modes_follow_hand_trace(mode, v_expected, s_expected):
    params = NeuronParams.deterministic(threshold=3, reset_value=0, reset_mode=mode, size=1)
    assert trace(params, [1, 1, 1, 2, 0, 5]) == (v_expected, s_expected)


def test_normal_reset_goes_to_reset_value():
    params = NeuronParams.deterministic(threshold=3, reset_value=-2, size=1)
    assert trace(params, [4, 2, 3]) == ([-2, 0, -2], [1, 0, 1])


def test_leak_is_added_after_integration_and_before_threshold():
    params = NeuronParams.deterministic(threshold=2, leak=-1, size=1)
    assert trace(params, [3, 0, 0, 1, 2]) == ([0, -1, -2, -2, -1], [1, 0, 0, 0, 0])


@pytest.mark.parametrize("kappa, mode, v_expected", [
    (True, RESET_NORMAL, [-1, -2, -2, 2]),      # saturate at -beta
    (False, RESET_NORMAL, [-1, -1, -1, 3]),     # reset to -R (R = 1)
    (False, RESET_LINEAR, [-1, -2, -5, -1]),    # V + beta
    (False, RESET_NONE, [-1, -4, -9, -5]),      # unchanged
])
def test_negative_threshold(kappa, mode, v_expected):
    params = NeuronParams.deterministic(threshold=5, reset_value=1, reset_mode=mode, neg_threshold=2,
                                        kappa=kappa, size=1)
    v, s = trace(params, [-1, -3, -5, 4])
    assert v == v_expected and s == [0, 0, 0, 0]


def test_leak_reversal_leaks_towards_zero():
    base = NeuronParams.deterministic(threshold=10, leak=-1, size=1)
    params = NeuronParams(**{**base.__dict__, "leak_reversal": np.array([True])})
    assert trace(params, [3, 0, -6, 0]) == ([2, 1, -4, -3], [0, 0, 0, 0])


def test_potential_saturates_at_20_bits():
    params = NeuronParams.deterministic(threshold=2 ** 18 - 1, reset_mode=RESET_NONE, size=1)
    v, _ = neuron.step(np.zeros((1, 1), np.int64), np.array([[2 ** 21]]), params)
    assert int(v[0, 0]) == 2 ** 19 - 1


def test_stochastic_modes_are_seeded_and_unbiased():
    base = NeuronParams.deterministic(threshold=4, leak=64, size=2000)
    params = NeuronParams(**{**base.__dict__, "stochastic_leak": np.ones(2000, bool),
                             "threshold_mask": np.full(2000, 3)})
    runs = []
    for _ in range(2):
        rng = np.random.default_rng(7)
        v, s = neuron.step(np.zeros((1, 2000), np.int64), np.zeros((1, 2000)), params, rng=rng)
        runs.append((v.copy(), s.copy()))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    # stochastic leak: V = Bernoulli(64/256); never reaches threshold 4 + eta
    assert abs(runs[0][0].mean() - 0.25) < 0.05 and not runs[0][1].any()
    with pytest.raises(ValueError, match="Generator"):
        neuron.step(np.zeros((1, 2000), np.int64), np.zeros((1, 2000)), params)


def test_stochastic_synapses_match_expected_mean():
    rng = np.random.default_rng(3)
    counts = np.full((1, 5000, 2), 10)
    weights = np.array([[128, -64]] * 5000)
    drive = neuron.stochastic_synaptic_input(counts, weights, rng)
    assert abs(drive.mean() - (10 * 0.5 - 10 * 0.25)) < 0.1
