"""ONNX export (dynamo, dynamic batch) of every model type, and onnxruntime's agreement with torch."""

import numpy as np
import onnx
import pytest
import torch
from torch import nn

from toolchain.baselines.onnx_export import check_agreement, export_onnx, onnx_session, run_session
from toolchain.errors import ToolchainError
from toolchain.models import build_model


def tiny_model(name: str) -> tuple[nn.Module, tuple[int, ...]]:
    size = 64 if name == "snn-deployable" else 32
    channels = 3 if name == "cnn-rgb" else 2
    config = dict(name=name, height=size, width=size, channels=4, hidden=8, in_channels=channels)
    if name.startswith("cnn"):
        config["in_frames"] = 2
    torch.manual_seed(3)
    model = build_model(config).eval()
    for module in model.modules():      # large enough weights that the SNN's layers spike
        if isinstance(module, nn.Conv2d):
            nn.init.uniform_(module.weight, -0.2, 0.8)
        elif isinstance(module, nn.Linear):
            nn.init.uniform_(module.weight, -0.2, 1.2)
    timesteps = 4 if name.startswith("snn") else 2
    return model, (timesteps, channels, size, size)


@pytest.mark.parametrize("name", ["snn", "snn-deployable", "cnn-dvs", "cnn-rgb"])
def test_export_runs_on_onnxruntime_and_matches_torch(name, tmp_path):
    model, shape = tiny_model(name)
    rng = np.random.default_rng(0)
    example = (rng.random((2, *shape)) < 0.3).astype(np.float32)
    path = export_onnx(model, torch.from_numpy(example), tmp_path / f"{name}.onnx")
    graph = onnx.load(str(path)).graph
    batch_dim = graph.input[0].type.tensor_type.shape.dim[0]
    assert batch_dim.dim_param and not batch_dim.HasField("dim_value")      # the batch stays dynamic
    assert [d.dim_value for d in graph.input[0].type.tensor_type.shape.dim[1:]] == list(shape)
    session = onnx_session(path, threads=1)
    for batch in (1, 5):              # batch sizes other than the example's
        x = (rng.random((batch, *shape)) < 0.3).astype(np.float32)
        agreement = check_agreement(model, session, x)
        assert agreement.ok, (name, batch, agreement)
    if name.startswith("snn"):        # the comparison is not vacuous: the SNN's output spikes fire
        with torch.no_grad():
            assert model(torch.from_numpy(x)).abs().sum() > 0
    assert not list(tmp_path.glob(".*"))                  # no temp file left behind


def test_agreement_detects_a_different_model(tmp_path):
    model, shape = tiny_model("cnn-dvs")
    x = np.random.default_rng(1).random((2, *shape)).astype(np.float32)
    session = onnx_session(export_onnx(model, torch.from_numpy(x), tmp_path / "m.onnx"), threads=1)
    with torch.no_grad():
        shift = 0.01 * float(model(torch.from_numpy(x)).abs().max()) + 1.0    # far beyond float32 noise
        model.head[-1].bias += shift
    agreement = check_agreement(model, session, x)
    assert not agreement.ok and agreement.max_abs_diff == pytest.approx(shift, rel=1e-3)
    assert run_session(session, x).shape == (2,)


def test_export_failure_is_one_line_toolchain_error(tmp_path):
    class Untraceable(nn.Module):
        def forward(self, x):
            if x.sum() > 0:            # data-dependent control flow: torch.export refuses it
                return x * 2
            return x

    with pytest.raises(ToolchainError, match="ONNX export of Untraceable failed"):
        export_onnx(Untraceable(), torch.zeros(2, 3), tmp_path / "u.onnx")
    assert not list(tmp_path.iterdir())
