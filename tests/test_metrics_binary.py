"""Metric functions against hand-computed cases."""

import math

import numpy as np
import pytest

from toolchain import metrics as M


def test_confusion_matrix_layout_is_tn_fp_fn_tp():
    y_true = np.array([0, 0, 0, 1, 1])
    y_pred = np.array([0, 1, 0, 1, 0])
    assert M.confusion_matrix(y_true, y_pred).tolist() == [[2, 1], [1, 1]]


def test_accuracy_and_f1_by_hand():
    y_true = np.array([0, 0, 0, 1, 1])
    y_pred = np.array([0, 1, 0, 1, 0])
    assert M.accuracy(y_true, y_pred) == pytest.approx(3 / 5)
    # TP 1, FP 1, FN 1: F1 = 2 / (2 + 1 + 1)
    assert M.f1_score(y_true, y_pred) == pytest.approx(0.5)


def test_always_stop_has_zero_f1_and_prior_accuracy():
    y_true = np.array([0, 0, 1])
    y_pred = np.zeros(3, int)
    assert M.f1_score(y_true, y_pred) == 0.0
    assert M.accuracy(y_true, y_pred) == pytest.approx(2 / 3)


def test_auc_by_hand_with_ties():
    # positives score 0.8 and 0.4; negatives 0.4, 0.1, 0.5.
    # pairs (pos > neg): 0.8 beats all 3; 0.4 beats 0.1, ties 0.4 (half), loses to 0.5 -> 4.5 / 6
    y = np.array([1, 1, 0, 0, 0])
    s = np.array([0.8, 0.4, 0.4, 0.1, 0.5])
    assert M.roc_auc(y, s) == pytest.approx(4.5 / 6)


def test_auc_perfect_inverted_constant_and_one_class():
    y = np.array([0, 0, 1, 1])
    assert M.roc_auc(y, np.array([0.1, 0.2, 0.8, 0.9])) == 1.0
    assert M.roc_auc(y, np.array([0.9, 0.8, 0.2, 0.1])) == 0.0
    assert M.roc_auc(y, np.zeros(4)) == 0.5
    assert math.isnan(M.roc_auc(np.array([1, 1]), np.array([0.3, 0.4])))


def test_wilson_interval_known_values():
    # 8 of 12: p = 0.667, Wilson 95 % (z = 1.96) is about (0.391, 0.862)
    low, high = M.wilson_interval(8, 12)
    assert low == pytest.approx(0.3906, abs=1e-3)
    assert high == pytest.approx(0.8619, abs=1e-3)
    low, high = M.wilson_interval(12, 12)
    assert high == 1.0 and low == pytest.approx(0.7575, abs=1e-3)
    assert M.wilson_interval(0, 10)[0] == 0.0


def test_classification_report_fields():
    report = M.classification_report(np.array([0, 1, 1, 0]), np.array([0, 1, 0, 0]), np.array([0.1, 0.9, 0.3, 0.2]))
    assert report["samples"] == 4 and report["correct"] == 3
    assert report["confusion"] == [[2, 0], [1, 1]]
    assert report["accuracy_ci95"][0] < 0.75 < report["accuracy_ci95"][1]
    assert report["auc"] == 1.0


def _report(labels, predictions, scores):
    return M.classification_report(np.array(labels), np.array(predictions), np.array(scores, float))


def test_auc_interval_is_hanley_mcneil():
    # Hanley & McNeil (1982), Table 1 style check: AUC 0.8 with 50 + 50 cases has SE about 0.0441
    low, high = M.auc_interval(0.8, 50, 50)
    assert (high - low) / 2 / 1.959963984540054 == pytest.approx(0.0441, abs=5e-4)
    assert math.isnan(M.auc_interval(0.8, 0, 10)[0])


def test_a_model_that_always_says_stop_did_not_learn():
    labels = [0] * 70 + [1] * 30
    report = _report(labels, [0] * 100, [0.0] * 100)
    assert report["always_stop_accuracy"] == 0.7
    reason = M.did_not_learn(report)
    assert "contains the always-stop rate 0.700" in reason and "AUC" in reason


def test_chance_ranking_did_not_learn_even_above_the_stop_rate():
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 2, 200)
    report = _report(labels, labels, rng.random(200))        # right decisions, random scores
    reason = M.did_not_learn(report)
    assert reason is not None and reason.startswith("AUC") and "contains 0.5" in reason


def test_a_model_that_learned_is_not_flagged():
    labels = [0] * 70 + [1] * 30
    predictions = labels[:]
    predictions[0] = 1                                       # 99 of 100 right
    scores = [float(p) for p in predictions]
    assert M.did_not_learn(_report(labels, predictions, scores)) is None


def test_pooled_report_without_auc_uses_its_parts():
    labels = [0] * 35 + [1] * 15
    silent = _report(labels, [0] * 50, [0.0] * 50)
    pooled = M.pooled_report([silent, silent])
    assert pooled["samples"] == 100 and pooled["always_stop_accuracy"] == 0.7 and "auc" not in pooled
    assert "AUC" in M.did_not_learn(pooled, [silent, silent])
    good = _report(labels, labels, [float(v) for v in labels])
    assert M.did_not_learn(M.pooled_report([good, good]), [good, good]) is None


def test_average_ranks_match_scipy_with_ties():
    from scipy.stats import rankdata

    from toolchain.metrics import average_ranks

    rng = np.random.default_rng(3)
    for size in (0, 1, 2, 7, 40):
        values = rng.integers(0, 4, size).astype(np.float64)     # few distinct values: many ties
        assert np.array_equal(average_ranks(values), rankdata(values))
