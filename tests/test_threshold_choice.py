"""examples/choose_binary_threshold.py: folds that keep the classes' shares, and the choice rule."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "examples" / "choose_binary_threshold.py"


def _module():
    spec = importlib.util.spec_from_file_location("choose_binary_threshold", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_folds_partition_the_split_and_keep_class_shares():
    m = _module()
    labels = np.array([0] * 40 + [1] * 20)
    folds = m.stratified_folds(labels, 3, seed=0)
    assert np.array_equal(np.sort(np.concatenate(folds)), np.arange(60))
    assert sorted(int(labels[f].sum()) for f in folds) == [6, 7, 7]          # 20 drive samples over 3 folds
    assert all(abs(len(f) - 20) <= 1 for f in folds)
    assert all(np.array_equal(a, b) for a, b in zip(folds, m.stratified_folds(labels, 3, seed=0)))


def test_choice_takes_accuracy_then_auc_then_the_default():
    m = _module()
    runs = [{"threshold": t, "fold": k, "accuracy": acc, "auc": auc}
            for t, acc, auc in (("0.25", 0.9, 0.95), ("0.375", 0.9, 0.99), ("0.5", 0.85, 1.0),
                                ("0.125,0.5", 0.85, 1.0)) for k in range(3)]
    assert m.choose(runs)[0] == "0.375"                     # equal accuracy: the higher AUC
    tied = [dict(r, accuracy=0.9, auc=0.95) for r in runs]
    assert m.choose(tied)[0] == "0.5"                       # all equal: the default binary threshold
    fewer = [r for r in tied if r["threshold"] != "0.5"]
    assert m.choose(fewer)[0] in ("0.25", "0.375")          # then one level before several
    assert m.choose(runs)[1]["0.5"]["accuracy_mean"] == 0.85


def test_candidates_name_their_encoding():
    m = _module()
    assert m.encoding_of("0.5") == {"encoding": "binary", "binary_threshold": 0.5}
    assert m.encoding_of("0.125,0.25,0.5") == {"encoding": "thermometer", "binary_thresholds": (0.125, 0.25, 0.5)}


def test_variants_compare_option_sets_ties_to_the_first():
    m = _module()
    variants = ["", "--init-from a/{model}/seed{seed}.pt", "--channels 32"]
    runs = [{"threshold": v, "fold": k, "accuracy": acc, "auc": 0.9}
            for v, acc in zip(variants, (0.9, 0.95, 0.95)) for k in range(3)]
    chosen, summary = m.choose(runs, variants)
    assert chosen == variants[1]                            # equal to the third: the earlier one
    assert list(summary) == variants
    assert m.choose([dict(r, accuracy=0.9) for r in runs], variants)[0] == ""


def test_threshold_candidates_become_the_encoding_they_name():
    """A threshold candidate runs as run_table options giving exactly its encoding."""
    import sys
    sys.path.insert(0, str(SCRIPT.parent))
    import run_table
    m = _module()
    base = ["--data", "carla-seed", "--out", "unused"]
    for candidate in ("0.5", "0.25", "0.125,0.25,0.5"):
        args = run_table.parse_args([*base, *m.encoding_argv(candidate)])
        options = run_table.encoding_options("snn-deployable", args)
        expected = m.encoding_of(candidate)
        if expected["encoding"] == "binary":
            assert options["binary_threshold"] == expected["binary_threshold"]
            assert options["encoding"] in (None, "binary") and options["binary_thresholds"] is None
        else:
            assert options["encoding"] == "thermometer"
            assert tuple(options["binary_thresholds"]) == expected["binary_thresholds"]


def test_candidate_with_a_missing_checkpoint_is_refused_before_training(tmp_path):
    import sys
    import pytest
    sys.path.insert(0, str(SCRIPT.parent))
    import run_table
    m = _module()
    args = run_table.parse_args(["--data", "carla-seed", "--out", "unused", "--init-from",
                                 str(tmp_path / "{model}" / "seed{seed}.pt")])
    with pytest.raises(SystemExit, match=r"no checkpoint at .*snn-deployable.seed0\.pt"):
        m.check_candidate(args, "snn-deployable")
    (tmp_path / "snn-deployable").mkdir()
    (tmp_path / "snn-deployable" / "seed0.pt").write_bytes(b"x")
    m.check_candidate(args, "snn-deployable")           # present: accepted (its content is checked when loaded)
