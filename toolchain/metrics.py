"""Binary classification metrics (numpy). Label 1 = drive is the positive class.

Confusion matrix layout: [[TN, FP], [FN, TP]] (rows: true stop, true drive; columns:
predicted stop, predicted drive).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.stats import rankdata


def _as_labels(y: np.ndarray) -> np.ndarray:
    return np.asarray(y).astype(np.int64).ravel()


def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """int64 [2, 2]: [[TN, FP], [FN, TP]]."""
    t, p = _as_labels(y_true), _as_labels(y_pred)
    return np.bincount(t * 2 + p, minlength=4).reshape(2, 2).astype(np.int64)


def accuracy(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    t, p = _as_labels(y_true), _as_labels(y_pred)
    return float(np.mean(t == p)) if len(t) else float("nan")


def f1_score(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """F1 of the drive class: 2 TP / (2 TP + FP + FN); 0 when there is no TP at all."""
    (_, fp), (fn, tp) = confusion_matrix(y_true, y_pred)
    denominator = 2 * tp + fp + fn
    return float(2 * tp / denominator) if denominator else 0.0


def roc_auc(y_true: np.ndarray, scores: np.ndarray) -> float:
    """Area under the ROC curve, the Mann-Whitney U form (ties count one half).

    NaN when the split has only one class.
    """
    t = _as_labels(y_true)
    s = np.asarray(scores, dtype=np.float64).ravel()
    n_pos = int(t.sum())
    n_neg = len(t) - n_pos
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = rankdata(s)     # average ranks for ties
    u = ranks[t == 1].sum() - n_pos * (n_pos + 1) / 2.0
    return float(u / (n_pos * n_neg))


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a proportion (95 % by default): (low, high)."""
    if trials <= 0:
        return (float("nan"), float("nan"))
    p = successes / trials
    denominator = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))


def classification_report(y_true: np.ndarray, y_pred: np.ndarray, scores: np.ndarray) -> dict:
    """All metrics of one split as JSON-ready values."""
    t, p = _as_labels(y_true), _as_labels(y_pred)
    correct = int(np.sum(t == p))
    low, high = wilson_interval(correct, len(t))
    return {"samples": int(len(t)), "correct": correct, "accuracy": accuracy(t, p),
            "accuracy_ci95": [low, high], "f1": f1_score(t, p), "auc": roc_auc(t, scores),
            "confusion": confusion_matrix(t, p).tolist()}
