"""Run Intel's Lava (fixed_pt) as the reference, in its own venv, through tools/lava_runner.py.

The venv (lava-nc 0.10.0, lava-dl 0.6.0, Python 3.10) is built by `make lava-env` into a per-user
cache directory keyed by the pins, so every clone and CI run reuses it:
$SNN_DEPLOY_LAVA_VENV, else ${XDG_CACHE_HOME:-~/.cache}/snn-deploy/lava-0.10.0-dl-0.6.0.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from hw_targets.errors import TargetError
from hw_targets.loihi.layers import QNetwork

LAVA_PINS = "lava-0.10.0-dl-0.6.0"
RUNNER = Path(__file__).resolve().parents[2] / "tools" / "lava_runner.py"


def lava_venv() -> Path:
    if os.environ.get("SNN_DEPLOY_LAVA_VENV"):
        return Path(os.environ["SNN_DEPLOY_LAVA_VENV"])
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "snn-deploy" / LAVA_PINS


def lava_python() -> Path | None:
    """The Lava venv's interpreter, or None when the venv has not been built."""
    python = lava_venv() / "bin" / "python"
    return python if python.is_file() and (lava_venv() / ".complete").is_file() else None


def _call(args: list[str], timeout: float) -> None:
    python = lava_python()
    if python is None:
        raise TargetError(f"Lava venv not found at {lava_venv()}; run `make lava-env`")
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.run([str(python), str(RUNNER), *args], capture_output=True, text=True,
                          timeout=timeout, env=env)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()[-5:]
        raise TargetError("Lava reference run failed: " + " | ".join(tail))


def run_chain(net: QNetwork, inputs: np.ndarray, num_weight_bits: list[int], steps: int,
              timeout: float = 600) -> dict[str, np.ndarray]:
    """Lava Dense -> LIF chain of `net` (dense layers; weights as given to Lava's Dense process).

    inputs int [N, T, n_in]; returns s{i}, u{i}, v{i} int [N, steps, n] and seconds [N].
    """
    spec: dict[str, np.ndarray] = {"input": np.asarray(inputs, np.int64), "n_layers": np.int64(len(net.layers)),
                                   "steps": np.int64(steps)}
    for i, layer in enumerate(net.layers):
        spec[f"w{i}"] = np.asarray(layer.weight, np.int64)
        spec[f"p{i}"] = np.asarray([layer.weight_exp, num_weight_bits[i], layer.du, layer.dv, layer.vth,
                                    layer.bias_exp], np.int64)
        bias = layer.bias if layer.bias is not None else np.zeros(layer.n_out, np.int64)
        spec[f"b{i}"] = np.asarray(bias, np.int64)
    with tempfile.TemporaryDirectory(prefix="snn-lava-") as tmp:
        np.savez(Path(tmp) / "spec.npz", **spec)
        _call(["chain", str(Path(tmp) / "spec.npz"), str(Path(tmp) / "out.npz")], timeout)
        with np.load(Path(tmp) / "out.npz") as data:
            return {k: data[k] for k in data.files}


def run_netx(net_path: str | Path, inputs: np.ndarray, steps: int | None = None, state: bool = True,
             timeout: float = 600) -> dict[str, np.ndarray]:
    """lava-dl netx.hdf5.Network of `net_path` on inputs [N, T, ...]; s{i} (and u{i}, v{i}) [N, steps, n]."""
    with tempfile.TemporaryDirectory(prefix="snn-lava-") as tmp:
        spec = {"input": np.asarray(inputs, np.int64)}
        if steps is not None:
            spec["steps"] = np.int64(steps)
        np.savez(Path(tmp) / "in.npz", **spec)
        args = ["netx", str(Path(net_path).resolve()), str(Path(tmp) / "in.npz"), str(Path(tmp) / "out.npz")]
        _call(args + ([] if state else ["--no-state"]), timeout)
        with np.load(Path(tmp) / "out.npz") as data:
            return {k: data[k] for k in data.files}
