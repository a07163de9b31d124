"""The demo's parallel phase: a step starts only after the steps it waits for, a free worker takes the
first ready one, every finished step is recorded, and a failure stops the steps that depend on it."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import pytest

from toolchain import demo
from toolchain.demo import DemoConfig, DemoRun, ParallelStep
from toolchain.errors import ToolchainError
from toolchain.run_manifest import RunManifest


class FakeRun(DemoRun):
    """Runs steps in this process: each sleeps its argv[0] seconds, or fails when argv[0] is 'fail'."""

    def __init__(self, out: Path) -> None:
        super().__init__(out, DemoConfig(), ["snn-deploy", "demo"])
        self.events: list[tuple[str, str]] = []
        self.lock = threading.Lock()

    def _run_logged(self, step: ParallelStep) -> float:
        with self.lock:
            self.events.append(("start", step.name))
        if step.argv[0] == "fail":
            raise ToolchainError(f"demo step {step.name!r} failed")
        time.sleep(float(step.argv[0]))
        with self.lock:
            self.events.append(("end", step.name))
        return float(step.argv[0])


def _step(name: str, seconds: float | str, *after: str) -> ParallelStep:
    return ParallelStep(name, [str(seconds)], [], after=tuple(after))


def test_dependencies_and_order(tmp_path):
    run = FakeRun(tmp_path)
    steps = [_step("train-a", 0.3), _step("train-b", 0.05), _step("export-b", 0.05, "train-b"),
             _step("simulate-b", 0.05, "export-b"), _step("export-a", 0.05, "train-a"), _step("train-c", 0.05)]
    run.steps_in_parallel(steps, workers=2)
    order = [name for kind, name in run.events if kind == "start"]
    ends = [name for kind, name in run.events if kind == "end"]
    for step in steps:
        for before in step.after:
            assert ends.index(before) < order.index(step.name), (before, step.name)
    # train-b's worker is free first, and export-b, ready then, comes before train-c in the list
    assert order.index("export-b") < order.index("train-c")
    recorded = [s.name for s in RunManifest.read(tmp_path).steps]
    assert recorded == [s.name for s in steps]
    assert all(s.config["parallel_workers"] == 2 for s in RunManifest.read(tmp_path).steps)


def test_failure_stops_dependants_and_names_the_step(tmp_path):
    run = FakeRun(tmp_path)
    steps = [_step("train-a", "fail"), _step("export-a", 0.01, "train-a"), _step("train-b", 0.05)]
    with pytest.raises(ToolchainError, match="train-a"):
        run.steps_in_parallel(steps, workers=2)
    assert ("start", "export-a") not in run.events
    assert ("end", "train-b") in run.events          # the independent step still finished


def test_unknown_dependency_is_refused(tmp_path):
    run = FakeRun(tmp_path)
    with pytest.raises(ToolchainError, match="unknown steps"):
        run.steps_in_parallel([_step("export-a", 0.01, "train-x")], workers=2)


def test_one_worker_runs_in_list_order(tmp_path):
    run = FakeRun(tmp_path)
    steps = [_step("train-a", 0.01), _step("export-a", 0.01, "train-a"), _step("train-b", 0.01)]
    run.steps_in_parallel(steps, workers=1)
    assert [name for kind, name in run.events if kind == "start"] == ["train-a", "export-a", "train-b"]


def test_demo_schedules_chips_behind_their_models(monkeypatch, tmp_path):
    """run_demo hands every export and simulation to the parallel phase, each behind its model."""
    captured: list[ParallelStep] = []

    def fake_parallel(self, steps, workers, seed=None):
        captured.extend(steps)
        raise ToolchainError("stop here")

    monkeypatch.setattr(DemoRun, "steps_in_parallel", fake_parallel)
    monkeypatch.setattr(DemoRun, "step", lambda self, name, argv, outputs, seed=None: None)
    with pytest.raises(ToolchainError, match="stop here"):
        demo.run_demo(tmp_path / "run", DemoConfig(samples=12))
    by_name = {s.name: s for s in captured}
    for target, model in demo.target_models():
        assert by_name[f"export-{target.name}"].after == (f"train-{model}",)
        previous = f"export-{target.name}"
        for preset in target.presets:       # presets one after the other: the second loads the compiled kernels
            assert by_name[f"simulate-{target.name}-{preset}"].after == (previous,)
            previous = f"simulate-{target.name}-{preset}"


def test_carla_demo_pretrains_the_deployable_snn(monkeypatch, tmp_path):
    """On the CARLA frames snn-deployable first learns on generated emulated scenes (float, no chip
    grid), then fine-tunes from that checkpoint with the cross-validated recipe."""
    captured: list[ParallelStep] = []
    stepped: list[str] = []

    def fake_parallel(self, steps, workers, seed=None):
        captured.extend(steps)
        raise ToolchainError("stop here")

    monkeypatch.setattr(DemoRun, "steps_in_parallel", fake_parallel)
    monkeypatch.setattr(DemoRun, "step", lambda self, name, argv, outputs, seed=None: stepped.append(name))
    config = DemoConfig(data="carla-seed", pretrain_samples=30)
    with pytest.raises(ToolchainError, match="stop here"):
        demo.run_demo(tmp_path / "run", config)
    assert stepped[0] == "pretrain-data"
    by_name = {s.name: s for s in captured}
    pretrain, finetune = by_name["pretrain-snn-deployable"], by_name["train-snn-deployable"]
    assert pretrain.argv[pretrain.argv.index("--data") + 1].endswith("pretrain.h5")
    assert pretrain.argv[-2:] == ["--chip-grid", "none"]
    assert finetune.after == ("pretrain-snn-deployable",)
    assert finetune.argv[finetune.argv.index("--data") + 1] == "carla-seed"
    assert finetune.argv[finetune.argv.index("--init-from") + 1] == str(pretrain.outputs[0])
    assert finetune.argv[finetune.argv.index("--lr") + 1] == repr(config.finetune_lr)
    assert "--init-from" not in by_name["train-snn-truenorth"].argv
    captured.clear()
    with pytest.raises(ToolchainError, match="stop here"):
        demo.run_demo(tmp_path / "scratch", DemoConfig(data="carla-seed", pretrain_samples=0))
    assert not any(s.name.startswith("pretrain") for s in captured)
