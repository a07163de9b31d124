"""Latency measurement: statistics over timed runs, machine description, CUDA path where a GPU exists."""

import numpy as np
import pytest
import torch
from torch import nn

from toolchain.baselines.timing import processor_name, time_cpu, time_torch


def test_processor_name_is_read_from_cpuinfo(tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    cpuinfo.write_text("processor\t: 0\nvendor_id\t: X\nmodel name\t: Test CPU 9000 @ 1 GHz\n")
    assert processor_name(cpuinfo) == "Test CPU 9000 @ 1 GHz"
    assert processor_name(tmp_path / "missing")       # falls back to something non-empty


def test_time_cpu_warms_up_then_times_each_run():
    calls = []
    seconds = time_cpu(lambda: calls.append(1), runs=7, warmup=3)
    assert len(calls) == 10 and seconds.shape == (7,) and (seconds >= 0).all()


def test_time_torch_reports_statistics_and_machine():
    model = nn.Sequential(nn.Flatten(), nn.Linear(12, 2))
    timing = time_torch(model, np.zeros((4, 3, 4), np.float32), runs=5, warmup=1)
    assert timing.runtime == "torch" and timing.device == "cpu" and timing.batch == 4
    assert 0 < timing.min_s <= timing.median_s <= timing.p90_s
    assert timing.throughput_per_s == pytest.approx(4 / timing.median_s)
    assert timing.threads == torch.get_num_threads() and "threads used" in timing.machine
    assert timing.below_min_runs                      # 5 < 100 runs is flagged, not hidden


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")
def test_time_torch_on_cuda_uses_the_gpu():
    model = nn.Sequential(nn.Flatten(), nn.Linear(12, 2))
    timing = time_torch(model, np.zeros((4, 3, 4), np.float32), runs=5, warmup=2, device="cuda")
    assert timing.device == "cuda" and timing.median_s > 0
    assert torch.cuda.get_device_name() in timing.machine
