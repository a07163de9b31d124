"""Training on a chip's integer grid, so that the chip decides every sample as the torch model does.

A float SNN rounded to Loihi's 8-bit weight mantissas after training fires differently near its
thresholds: on the emulated 1,000-sample set, 3 of 333 test decisions of a trained snn-deployable
changed on the Loihi simulator (drive-minus-stop counts -5 -> 0, -5 -> 1, -1 -> 2). This module
removes that gap instead of measuring it:

1. `fold_batchnorm(model)`: every Conv2d + BatchNorm2d pair becomes one Conv2d with bias, exactly
   as the NIR export folds it (toolchain.fold_bn), and the model config says batch_norm False;
2. `LoihiGridLayer`: a wrapper whose forward uses the weights and bias rounded to the grid the Loihi
   quantizer will choose for them (hw_targets.loihi.quantize.grid_for: per-layer scale, conv weight
   exponent, even 8-bit mantissas, 13-bit bias mantissas), with straight-through gradients, so a few
   epochs of fine-tuning adapt the network to its own rounding;
3. `bake_loihi_units(model)`: the wrappers become plain layers holding the integers themselves
   (weights mantissa x 2^exp, biases as mantissas) and each spiking layer's threshold becomes
   ceil(v_threshold x scale). Spikes are binary and the neurons memoryless (state reset every
   step), so a layer's output is unchanged by this rescaling; every sum is an integer below 2^24,
   so torch's float32 arithmetic is exact; and the Loihi quantizer maps such integer layers at
   scale 1 with vth = threshold - 1 (its `integer_grid`), which is the same spike test.

The torch model that `evaluate` scores is then the integer network the chip runs, decision for
decision. Exactness needs memoryless neurons (reset_interval 1): with a membrane decay the chip's
shifts round where float multiplies. Other networks can still be fine-tuned on the grid, as an
approximation, but are not baked.
"""

from __future__ import annotations

import math

import torch
from spikingjelly.activation_based import layer, neuron
from torch import nn
from torch.nn import functional as F

from toolchain.errors import ToolchainError
from toolchain.fold_bn import fold_torch_pair

GRID_TARGETS = ("loihi", "none")


def _weight_layers(net: nn.Sequential) -> list[tuple[int, nn.Module, int]]:
    """(index, weight layer, index of the spiking layer it feeds) for every Conv2d / Linear of `net`."""
    found = []
    modules = list(net)
    for index, module in enumerate(modules):
        if isinstance(module, (nn.Conv2d, nn.Linear)):
            follower = next((j for j in range(index + 1, len(modules))
                             if isinstance(modules[j], neuron.BaseNode)), None)
            between = modules[index + 1:follower] if follower is not None else []
            if follower is None or any(isinstance(m, (nn.Conv2d, nn.Linear, nn.AvgPool2d)) for m in between):
                raise ToolchainError(f"layer {index} ({type(module).__name__}) does not feed a spiking layer "
                                     "directly; chip-grid training needs synapse -> neuron blocks")
            found.append((index, module, follower))
    return found


def fold_batchnorm(model: nn.Module) -> None:
    """Fold each Conv2d + BatchNorm2d of model.net into one biased Conv2d (in place, eval statistics)."""
    net = model.net
    modules = list(net)
    kept: list[nn.Module] = []
    skip = False
    for index, module in enumerate(modules):
        if skip:
            skip = False
            continue
        following = modules[index + 1] if index + 1 < len(modules) else None
        if isinstance(module, nn.Conv2d) and isinstance(following, nn.BatchNorm2d):
            weight, bias = fold_torch_pair(module, following)
            conv = layer.Conv2d(module.in_channels, module.out_channels, module.kernel_size, stride=module.stride,
                                padding=module.padding, dilation=module.dilation, groups=module.groups, bias=True)
            with torch.no_grad():
                conv.weight.copy_(torch.from_numpy(weight))
                conv.bias.copy_(torch.from_numpy(bias))
            conv.step_mode = getattr(module, "step_mode", "m")
            kept.append(conv)
            skip = True
        else:
            kept.append(module)
    model.net = nn.Sequential(*kept)


def _loihi_grid(weight: torch.Tensor, bias: torch.Tensor, v_threshold: float, kind: str) -> tuple[float, int]:
    from hw_targets.loihi.quantize import grid_for

    return grid_for(weight.detach().double().cpu().numpy(), bias.detach().double().cpu().numpy(),
                    v_threshold, kind)


def _round_ste(x: torch.Tensor) -> torch.Tensor:
    return x + (torch.round(x) - x).detach()


class LoihiGridLayer(nn.Module):
    """A Conv2d or Linear whose forward uses its weights and bias rounded to the Loihi grid (STE)."""

    def __init__(self, inner: nn.Module, v_threshold: float) -> None:
        super().__init__()
        self.inner = inner
        self.v_threshold = float(v_threshold)
        self.kind = "conv" if isinstance(inner, nn.Conv2d) else "dense"
        if inner.bias is None:
            inner.bias = nn.Parameter(torch.zeros(inner.weight.shape[0]))

    def grid(self) -> tuple[float, int]:
        return _loihi_grid(self.inner.weight, self.inner.bias, self.v_threshold, self.kind)

    def integers(self) -> tuple[torch.Tensor, torch.Tensor, float]:
        """(weights in a_in units, bias mantissas, scale), with straight-through gradients."""
        from hw_targets.loihi.chip import DEFAULT_CHIP

        scale, exp = self.grid()
        step = 2 ** (9 - DEFAULT_CHIP.weight_bits)
        lim_b = 2 ** (DEFAULT_CHIP.bias_mant_bits - 1)
        mant = _round_ste(self.inner.weight * (scale / 2 ** exp / step)) * step
        mant = mant.clamp(-256, 256 - step)
        bias = _round_ste(self.inner.bias * scale).clamp(-lim_b, lim_b - 1)
        return mant * 2 ** exp, bias, scale

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w_int, b_int, scale = self.integers()
        w, b = w_int / scale, b_int / scale
        if self.kind == "dense":
            return F.linear(x, w, b)
        inner = self.inner
        flat = x.flatten(0, 1)
        out = F.conv2d(flat, w, b, inner.stride, inner.padding, inner.dilation, inner.groups)
        return out.view(x.shape[0], x.shape[1], *out.shape[1:])


def grid_obstacle(net: nn.Sequential) -> str | None:
    """Why `net` cannot train on the Loihi grid as the quantizer maps it, or None.

    The quantizer folds a pooling layer into the synapses after it, so that layer's chip weights are
    not its own weights on a grid; the grid here is per weight layer."""
    for index, module in enumerate(net):
        if isinstance(module, (nn.AvgPool2d, nn.MaxPool2d)):
            return (f"layer {index} ({type(module).__name__}): pooling folds into the next layer's chip weights; "
                    "chip-grid training needs stride-2 convolutions (snn-deployable --pooling stride)")
    return None


def wrap_loihi_grid(model: nn.Module) -> None:
    """Replace each weight layer of model.net (BN already folded) by a LoihiGridLayer (in place)."""
    net = model.net
    obstacle = grid_obstacle(net)
    if obstacle:
        raise ToolchainError(obstacle)
    for index, module, follower in _weight_layers(net):
        net[index] = LoihiGridLayer(module, float(net[follower].v_threshold))


@torch.no_grad()
def bake_loihi_units(model: nn.Module) -> list[float]:
    """Turn every LoihiGridLayer into a plain layer of chip integers; return the new thresholds in order."""
    net = model.net
    for index, module in enumerate(list(net)):
        if not isinstance(module, LoihiGridLayer):
            continue
        w_int, b_int, scale = module.integers()
        plain = module.inner
        plain.weight.copy_(w_int)
        plain.bias.copy_(b_int)
        net[index] = plain
        follower = next(j for j in range(index + 1, len(net)) if isinstance(net[j], neuron.BaseNode))
        theta = float(math.ceil(module.v_threshold * scale - 1e-6))
        if theta >= 2 ** 24:
            raise ToolchainError(f"layer {index}: threshold {theta:.0f} in chip units is not exact in float32")
        net[follower].v_threshold = theta
    return [float(m.v_threshold) for m in net if isinstance(m, neuron.BaseNode)]


def max_abs_sum(model: nn.Module) -> float:
    """Largest possible |sum| into any neuron of a baked model (all inputs spiking): must stay below 2^24."""
    worst = 0.0
    for module in model.net:
        if isinstance(module, (nn.Conv2d, nn.Linear)):
            w = module.weight.detach().double().reshape(module.weight.shape[0], -1)
            worst = max(worst, float(w.abs().sum(1).max() + module.bias.detach().abs().max()))
    return worst


def check_exact(model: nn.Module) -> None:
    """Refuse a baked model whose integer sums could leave float32's exact range."""
    worst = max_abs_sum(model)
    if worst >= 2 ** 24:
        raise ToolchainError(f"chip-unit model: a neuron's input can reach {worst:.0f} >= 2^24, beyond float32's "
                             "exact integers")


def state_reset_every_step(model: nn.Module) -> bool:
    from toolchain.models.neurons import reset_interval_of

    return reset_interval_of(model.net) == 1


def grid_metrics_note(before: dict, after: dict) -> dict:
    """What fine-tuning on the grid did, per split: accuracy and AUC before (float) and after (chip units)."""
    return {split: {"float_accuracy": before[split]["accuracy"], "grid_accuracy": after[split]["accuracy"],
                    "float_auc": before[split]["auc"], "grid_auc": after[split]["auc"]}
            for split in after if split in before}
