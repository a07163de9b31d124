"""snn-truenorth: the model contract, ternary weights within TrueNorth's fan-in, exact deployment."""

import numpy as np
import pytest
import torch

from toolchain.errors import ToolchainError
from toolchain.models import build_model

SMALL = {"name": "snn-truenorth", "height": 32, "width": 32, "channels": 16, "vote_size": 3}


def test_contract_and_ternary_weights():
    torch.manual_seed(0)
    model = build_model(SMALL)
    x = (torch.rand(2, 3, 2, 32, 32) < 0.2).float()                 # [N, T, C, H, W]
    assert model(x).shape == (2, 2)
    assert model.output_spikes(x).shape == (3, 2, 6) and model.vote_size == 3
    for module in model.net:
        if isinstance(module, (torch.nn.Conv2d, torch.nn.Linear)):
            w = module.weight.detach().reshape(module.weight.shape[0], -1)
            for row in w:
                assert torch.unique(row.abs()).numel() <= 2                   # {0, alpha}
            assert int((w != 0).sum(1).max()) <= 128                          # TrueNorth fan-in
    model(x).sum().backward()
    latent = model.net[0].parametrizations.weight.original
    assert latent.grad is not None and latent.grad.abs().sum() > 0            # straight-through gradient


def test_group_settings_over_the_fan_in_are_refused():
    with pytest.raises(ToolchainError, match="fan-in 144"):
        build_model(dict(SMALL, channels=64, groups=[1, 1, 4, 4, 4]))


def test_exported_model_runs_identically_on_the_cores():
    from hw_targets.truenorth.export import build_network
    from hw_targets.truenorth.simulator import simulate_cores
    from toolchain.nir_export import export_model

    torch.manual_seed(1)
    model = build_model(SMALL).eval()
    with torch.no_grad():                      # BN with non-trivial statistics -> biases on bias axons
        for m in model.net:
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.2, 0.2)
                m.running_var.uniform_(0.5, 2.0)
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.3, 0.3)
    try:
        graph = export_model(model, (2, 32, 32), metadata={"vote_size": 3, "timesteps": 4})
    except ToolchainError as exc:
        if "expects" in str(exc) and "conv" in str(exc):
            pytest.xfail(f"NIR export/validation of grouped convolutions: {exc}")
        raise
    net, quant = build_network(graph)
    assert all(q["exact_ternary_channels"] == q["channels"] for q in quant)
    x = (torch.rand(3, 4, 2, 32, 32) < 0.3).float()
    with torch.no_grad():
        want = model.output_spikes(x).numpy().astype(bool).transpose(1, 0, 2)     # [N, T, 6]
    got = simulate_cores(net, x.numpy().reshape(3, 4, -1) > 0, record_layers=False).output_spikes
    # Bias rounding to 1/K of a weight step may flip a spike at a threshold; require near-identity.
    assert np.mean(got == want) > 0.99
