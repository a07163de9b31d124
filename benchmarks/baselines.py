"""CPU baselines of the paper-sized models: onnxruntime against torch eager, measured in one run.

Models as the paper (after Fang et al. 2021): `snn` on 2 x 144 x 128 ON/OFF frames over T = 2
steps (right half of the 288 x 512 sensor, 2x downsampled), `cnn-dvs` on the two observations'
ON/OFF frames stacked (4 x 144 x 128), `cnn-rgb` on the two RGB frames stacked (6 x 144 x 128).
Weights are the builders' random initialisation unless checkpoints are given: dense runtimes take
the same time whatever the weights, but the SNN's spike-driven counts need trained weights.

Prints, per model and batch size, the median and p90 latency (measured) of each runtime and
the ratio onnxruntime / torch eager, with the machine; the paper's Table 1 (one unsynchronised
GPU inference on an RTX 3060) is printed beside them for reference, not as a comparison.

    .venv/bin/python benchmarks/baselines.py [--runs 100] [--batch 1 32] [--models snn cnn-dvs cnn-rgb]
        [--threads N] [--device cpu|cuda] [--checkpoint snn=PATH ...] [--json FILE]

On an idle 2-core machine this takes roughly 10 minutes at the defaults; the SNN at batch 32 in
torch eager dominates.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# Paper, Table 1: one inference, RTX 3060, no warm-up or synchronisation (seconds).
PAPER_TABLE1_S = {"snn": 0.0059, "cnn-dvs": 0.0015, "cnn-rgb": 0.0021}
SENSOR = (288, 512)      # the paper's DVS/RGB sensor, height x width


def paper_setup(name: str) -> tuple[dict, dict]:
    """(model_config, data_config) of the paper-sized model: right half, 2x downsampled."""
    from toolchain.preprocess import make_data_config

    modality = "rgb" if name == "cnn-rgb" else "dvs"
    data_config = make_data_config("carla-seed", *SENSOR, modality=modality, crop="right-half", downsample=2,
                                   bins_per_observation=1, encoding="rgb" if modality == "rgb" else "counts")
    model_config = {"name": name, "height": data_config["height"], "width": data_config["width"],
                    "in_channels": 3 if modality == "rgb" else 2}
    if name.startswith("cnn"):
        model_config["in_frames"] = data_config["timesteps"]
    return model_config, data_config


def model_and_inputs(name: str, checkpoint: Path | None, batch: int, use_data: bool):
    import numpy as np

    from toolchain.baselines.inputs import sample_shape, synthetic_inputs
    from toolchain.models import build_model, model_kind

    if checkpoint is not None:
        from toolchain.checkpoint import load_checkpoint

        ckpt = load_checkpoint(checkpoint)
        model, model_config, data_config = ckpt.build_model(), ckpt.model_config, ckpt.data_config
    else:
        import torch

        torch.manual_seed(0)
        model_config, data_config = paper_setup(name)
        model = build_model(model_config).eval()
    shape = sample_shape(name, model_config, data_config)
    source = "synthetic Bernoulli(0.1) events"
    samples = None
    if use_data:
        try:
            from toolchain.baselines.inputs import load_samples

            samples = load_samples(data_config["source"], data_config, "test_in", None, shape)
            source = f"{data_config['source']} test_in ({len(samples)} samples)"
        except Exception as exc:          # the benchmark still times on synthetic input
            print(f"  ({name}: data {data_config['source']!r} not usable, {exc}; timing on synthetic input)")
    if samples is None:
        samples = synthetic_inputs(shape, batch, seed=0)
    return model, model_kind(name) == "spiking", shape, np.ascontiguousarray(samples), source


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--models", nargs="+", default=["snn", "cnn-dvs", "cnn-rgb"])
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 32])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--warmup", type=int, default=10)
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--device", choices=("cpu", "cuda"), default="cpu",
                        help="cpu: onnxruntime vs torch eager; cuda: torch on the GPU (CUDA events)")
    parser.add_argument("--checkpoint", nargs="*", default=[], help="NAME=PATH trained checkpoints to use")
    parser.add_argument("--no-data", action="store_true", help="time on synthetic input even if data exist")
    parser.add_argument("--json", type=Path, default=None, help="also write the counter records here")
    args = parser.parse_args(argv)

    import torch
    from tabulate import tabulate

    from toolchain.baselines.run import BaselineSettings, measure_model

    checkpoints = dict(item.split("=", 1) for item in args.checkpoint)
    settings = BaselineSettings(device=args.device, batches=tuple(args.batch), runs=args.runs, warmup=args.warmup,
                                threads=args.threads)
    rows, all_records, machine = [], [], None
    for name in args.models:
        started = time.perf_counter()
        model, spiking, shape, samples, source = model_and_inputs(
            name, Path(checkpoints[name]) if name in checkpoints else None, max(args.batch), not args.no_data)
        records = measure_model(model, name, spiking, shape, settings, samples, source)
        all_records += records
        by_target = {r.target: r for r in records}
        if args.device == "cuda":
            gpu = by_target["cuda-torch"]
            machine = gpu.extra["timing"][0]["machine"]
            for t in gpu.extra["timing"]:
                rows.append([name, "x".join(map(str, shape)), t["batch"], t["median_s"] * 1e3, t["p90_s"] * 1e3,
                             t["throughput_per_s"], gpu.resources["dense_macs"] / 1e6,
                             PAPER_TABLE1_S.get(name, float("nan")) * 1e3])
            print(f"  {name}: done in {time.perf_counter() - started:.0f} s", flush=True)
            continue
        ort, eager = by_target["cpu-onnxruntime"], by_target["cpu-torch"]
        machine = ort.extra["timing"][0]["machine"]
        for t_ort, t_eager in zip(ort.extra["timing"], eager.extra["timing"]):
            rows.append([name, "x".join(map(str, shape)), t_ort["batch"],
                         t_eager["median_s"] * 1e3, t_eager["p90_s"] * 1e3,
                         t_ort["median_s"] * 1e3, t_ort["p90_s"] * 1e3,
                         t_ort["median_s"] / t_eager["median_s"],
                         t_ort["throughput_per_s"], ort.resources["dense_macs"] / 1e6,
                         ort.extra["onnx"]["max_abs_diff_vs_torch"],
                         PAPER_TABLE1_S[name] * 1e3 if name in PAPER_TABLE1_S else None,
                         t_ort["load_avg_1min"]])
        print(f"  {name}: done in {time.perf_counter() - started:.0f} s (inputs: {source})", flush=True)
    print()
    if args.device == "cuda":
        print(tabulate(rows, headers=["model", "input T x C x H x W", "batch", "cuda median ms", "cuda p90 ms",
                                      "samples/s", "dense MMAC", "paper ms (RTX 3060)"], floatfmt=".4g"))
    else:
        print(tabulate(rows, headers=["model", "input T x C x H x W", "batch", "torch median ms", "torch p90 ms",
                                      "ort median ms", "ort p90 ms", "ort / torch", "ort samples/s",
                                      "dense MMAC", "ort-torch max|diff|", "paper ms (RTX 3060)", "load avg"],
                       floatfmt=".4g"))
    print(f"\nmeasured on: {machine}; torch {torch.__version__}; {args.runs} runs after {args.warmup} warm-up "
          f"per batch; paper column: Table 1, one GPU inference without warm-up or synchronisation")
    if args.json:
        args.json.write_text(json.dumps([r.to_dict() for r in all_records], indent=2, sort_keys=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
