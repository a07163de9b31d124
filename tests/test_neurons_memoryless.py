"""The memoryless fast path of the reset neurons equals SpikingJelly's own kernel bit for bit."""

from __future__ import annotations

import pytest
import torch
from spikingjelly.activation_based import functional, neuron, surrogate

from toolchain.models import neurons
from toolchain.models.neurons import ResetIFNode, ResetLIFNode, ResetParametricLIFNode

NODES = {
    "lif decay_input": lambda: ResetLIFNode(tau=2.0, decay_input=True, v_threshold=1.0, v_reset=0.0,
                                            surrogate_function=surrogate.ATan(alpha=2.0), reset_interval=1),
    "lif no decay_input, threshold 37": lambda: ResetLIFNode(tau=3.0, decay_input=False, v_threshold=37.0, v_reset=0.0,
                                                             surrogate_function=surrogate.ATan(alpha=2.0),
                                                             detach_reset=True, reset_interval=1),
    "if sigmoid": lambda: ResetIFNode(v_threshold=1.0, v_reset=0.0, surrogate_function=surrogate.Sigmoid(alpha=4.0),
                                      reset_interval=1),
}


def _run(node: torch.nn.Module, x: torch.Tensor, fast: bool, monkeypatch) -> tuple[torch.Tensor, torch.Tensor]:
    if not fast:
        monkeypatch.setattr(type(node), "_memoryless_step", lambda self, rows: None)
    functional.set_step_mode(node, "m")
    x = x.clone().requires_grad_(True)
    out = node(x)
    # a weighted sum, so every element's gradient is checked, not just their total
    (out * torch.linspace(-1, 2, out.numel()).view_as(out)).sum().backward()
    monkeypatch.undo()
    return out.detach(), x.grad


@pytest.mark.parametrize("name", sorted(NODES))
def test_fast_path_equals_library_kernel(name, monkeypatch):
    torch.manual_seed(0)
    scale = 40.0 if "37" in name else 1.5
    x = torch.randn(2, 5, 3, 7, 6) * scale
    x[0, 0, 0, 0, :3] = torch.tensor([1.0, 2.0, 37.0])           # exactly at thresholds (x / tau and x)
    fast_out, fast_grad = _run(NODES[name](), x, True, monkeypatch)
    slow_out, slow_grad = _run(NODES[name](), x, False, monkeypatch)
    assert fast_out.sum() > 0 and fast_out.sum() < fast_out.numel()
    assert torch.equal(fast_out, slow_out)
    assert torch.equal(fast_grad, slow_grad)


def test_fast_path_taken_only_where_exact():
    x = torch.randn(10, 4)
    plain = NODES["lif decay_input"]()
    assert plain._memoryless_step(x) is not None
    plif = ResetParametricLIFNode(init_tau=2.0, v_reset=0.0, reset_interval=1)
    assert plif._memoryless_step(x) is None           # learnable tau: the library's path
    soft_to_one = ResetLIFNode(tau=2.0, v_reset=1.0, reset_interval=1)
    assert soft_to_one._memoryless_step(x) is None    # rest is not 0
    recording = ResetLIFNode(tau=2.0, v_reset=0.0, reset_interval=1, store_v_seq=True)
    assert recording._memoryless_step(x) is None      # the caller wants the voltages
    custom = ResetLIFNode(tau=2.0, v_reset=0.0, reset_interval=1, surrogate_function=lambda v: (v >= 0).float())
    assert custom._memoryless_step(x) is None         # a surrogate the kernel does not know


def test_state_carried_neurons_unchanged(monkeypatch):
    """reset_interval 2 (state within an observation) still runs SpikingJelly's multi-step kernel."""
    called = []
    monkeypatch.setattr(neurons.StateResetMixin, "_memoryless_step", lambda self, rows: called.append(1))
    node = ResetLIFNode(tau=2.0, v_reset=0.0, reset_interval=2)
    functional.set_step_mode(node, "m")
    reference = neuron.LIFNode(tau=2.0, v_reset=0.0, step_mode="m")
    x = torch.rand(4, 3, 5) * 3
    expected = torch.cat([reference(x[:2]), (reference.reset(), reference(x[2:]))[1]])
    assert torch.equal(node(x), expected)
    assert not called
