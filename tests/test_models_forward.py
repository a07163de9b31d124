"""Every registered model: builds from a config, runs a forward pass, honours its contracts."""

import pytest
import torch
from spikingjelly.activation_based import layer, neuron
from torch import nn

from toolchain.errors import ToolchainError
from toolchain.models import MODEL_NAMES, build_model, model_kind
from toolchain.models.snn import vote_rates

TINY = {"height": 32, "width": 32, "channels": 4, "hidden": 8}


def tiny(name: str, **extra) -> nn.Module:
    config = dict(TINY, name=name, **extra)
    if name == "cnn-rgb":
        config["in_channels"] = 3
    return build_model(config)


def test_registry_names():
    assert {"snn", "snn-deployable", "cnn-dvs", "cnn-rgb"} <= set(MODEL_NAMES)


@pytest.mark.parametrize("name", ["snn", "snn-deployable", "cnn-dvs", "cnn-rgb"])
def test_forward_shapes(name):
    torch.manual_seed(0)
    model = tiny(name)
    channels = 3 if name == "cnn-rgb" else 2
    out = model(torch.rand(3, 2, channels, 32, 32))
    if model_kind(name) == "spiking":
        assert out.shape == (3, 2)
        assert float(out.detach().min()) >= 0.0 and float(out.detach().max()) <= 1.0
    else:
        assert out.shape == (3,)


@pytest.mark.parametrize("name", ["snn", "snn-deployable"])
def test_spiking_net_contract(name):
    model = tiny(name, vote_size=3)
    assert isinstance(model.net, nn.Sequential) and model.vote_size == 3
    assert all(getattr(m, "step_mode", "m") == "m" for m in model.net)
    spikes = model.net(torch.rand(4, 2, 2, 32, 32))      # [T, N, C, H, W]
    assert spikes.shape == (4, 2, 6)
    assert set(torch.unique(spikes).tolist()) <= {0.0, 1.0}


def test_deployable_uses_only_hardware_layers():
    model = tiny("snn-deployable")
    allowed = (layer.Conv2d, layer.BatchNorm2d, layer.Flatten, layer.Dropout, layer.Linear, neuron.LIFNode)
    assert all(isinstance(m, allowed) for m in model.net)
    lifs = [m for m in model.net if isinstance(m, neuron.LIFNode)]
    assert all(m.decay_input is False and m.v_reset == 0.0 and m.v_threshold == 1.0 and m.tau == 2.0 for m in lifs)
    assert all(m.stride == (2, 2) for m in model.net if isinstance(m, layer.Conv2d))
    pooled = tiny("snn-deployable", pooling="avgpool")
    assert any(isinstance(m, layer.AvgPool2d) for m in pooled.net)
    assert not any(isinstance(m, layer.MaxPool2d) for m in pooled.net)


def test_state_is_reset_between_calls():
    torch.manual_seed(0)
    model = tiny("snn").eval()
    x = torch.rand(2, 2, 2, 32, 32)
    first = model(x)
    assert torch.equal(first, model(x))


def test_vote_rates_all_and_last():
    spikes = torch.zeros(2, 1, 4)          # T=2, N=1, 2 classes x vote 2
    spikes[0, 0, :2] = 1                    # stop group fires at t=0
    spikes[1, 0, 2] = 1                     # one drive neuron at t=1
    assert vote_rates(spikes, 2, "all").tolist() == [[0.5, 0.25]]
    assert vote_rates(spikes, 2, "last").tolist() == [[0.0, 0.5]]


def test_plif_option_learns_tau():
    model = tiny("snn", plif=True)
    assert any(isinstance(m, neuron.ParametricLIFNode) for m in model.net)


def test_bad_configs_are_one_line_errors():
    with pytest.raises(ToolchainError, match="unknown model 'resnet'"):
        build_model({"name": "resnet"})
    with pytest.raises(ToolchainError, match="too small"):
        build_model({"name": "snn", "height": 16, "width": 64})
    with pytest.raises(ToolchainError, match="unknown config keys"):
        build_model({"name": "cnn-dvs", "chanels": 4})
    with pytest.raises(ToolchainError, match="readout"):
        tiny("snn", readout="first")
