"""Training loop for every registered model: MSE on firing rate (spiking) or BCE (CNN).

`train_model` is the one entry point (CLI, demo and the examples' table script call it).
It prepares the data once, trains with Adam, measures train / in-domain / out-of-domain
accuracy in eval mode after every epoch, and writes into out_dir:
  checkpoint.pt  (toolchain.checkpoint format), metrics.json, curves.png.
The final epoch's weights are kept: there is no validation split to select on, and choosing
an epoch by its test accuracy would overstate it.

Determinism: the seed fixes weight init (torch), data order (numpy Generator), dropout
(torch's global generator) and augmentation (its own torch Generator); deterministic
algorithms are requested, so one seed gives the same checkpoint on the same machine.
"""

from __future__ import annotations

import json
import math
import random
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from toolchain.augment import random_crop_resize
from hw_targets.readout import decide_difference
from toolchain.checkpoint import Checkpoint, atomic_write, save_checkpoint
from toolchain.decision import calibrate_margin
from toolchain.errors import ToolchainError
from toolchain.evaluate import EVAL_SPLITS, evaluate_prepared, predict, prepare_all
from toolchain.metrics import accuracy, roc_auc
from toolchain.models import build_model, model_kind
from toolchain.plots import plot_curves

CHECKPOINT_NAME = "checkpoint.pt"
METRICS_NAME = "metrics.json"
CURVES_NAME = "curves.png"
DECISIONS = ("calibrated", "argmax")


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2 ** 32)
    torch.manual_seed(seed)
    torch.use_deterministic_algorithms(True, warn_only=True)


def complete_model_config(model_name: str, model_config: dict, sample_shape: tuple[int, ...]) -> dict:
    """The model config with the input geometry [T, C, H, W] taken from the prepared data."""
    frames, channels, height, width = (int(v) for v in sample_shape)
    config = dict(model_config, name=model_name, in_channels=channels, height=height, width=width)
    if model_kind(model_name) == "cnn":
        config["in_frames"] = frames
    return config


def switch_off_dropout(model: torch.nn.Module) -> None:
    """Eval mode for dropout layers only (torch's and SpikingJelly's, which is no nn.Dropout)."""
    for module in model.modules():
        if "Dropout" in type(module).__name__:
            module.eval()


@torch.no_grad()
def recompute_bn_statistics(model: torch.nn.Module, inputs: np.ndarray, batch_size: int) -> None:
    """Replace every BatchNorm's running mean (and variance) by their average over `inputs`.

    Why: on sparse DVS frames the first conv's output variance is ~1e-4, while BN's running_var
    starts at 1 and, with momentum 0.1 and 5 batches an epoch (60 samples / 12), needs ~15 epochs to
    come down. Until then eval mode divides by a variance ~100x too large; for a spiking net that
    silences the first layer and with it every output neuron, so each sample gets the same (tied)
    rates and the decision is always "stop". Dropout is off and weights are untouched here.
    """
    norms = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]
    if not norms:
        return
    was_training = model.training
    momenta = [m.momentum for m in norms]
    model.train()
    switch_off_dropout(model)
    for m in norms:
        m.reset_running_stats()
    seen = 0
    for start in range(0, len(inputs), batch_size):
        batch = np.ascontiguousarray(inputs[start:start + batch_size])
        for m in norms:              # running average weighted by samples: exact mean over `inputs`
            m.momentum = len(batch) / (seen + len(batch))
        model(torch.from_numpy(batch))
        seen += len(batch)
    for m, momentum in zip(norms, momenta):
        m.momentum = momentum
    model.train(was_training)


def loss_fn(kind: str, outputs: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    if kind == "spiking":
        return F.mse_loss(outputs, F.one_hot(labels, 2).to(outputs.dtype))
    return F.binary_cross_entropy_with_logits(outputs, labels.to(outputs.dtype))


def epoch_scores(model: torch.nn.Module, prepared: dict, batch_size: int,
                 calibrate_decision: bool = False) -> tuple[dict, dict]:
    """Eval-mode (accuracy, ROC AUC) per split, plus "test" = test_in and test_out together.

    AUC is kept per epoch because a rate-coded net can rank drive above stop long before any
    drive rate crosses the decision rule, which accuracy alone would hide.
    calibrate_decision: spiking models: first set model.decision_margin from the train split's
    spike-count differences (toolchain.decision), then score every split with it.
    """
    accs, aucs, joined = {}, {}, {"y": [], "pred": [], "score": []}
    splits = sorted(prepared, key=lambda name: name != "train")     # train first: it sets the margin
    for split in splits:
        x, y = prepared[split]
        pred, score = predict(model, x, batch_size)
        if calibrate_decision and split == "train":
            model.decision_margin = calibrate_margin(y, score.astype(np.int64))
            pred = decide_difference(score.astype(np.int64), model.decision_margin)
        accs[split], aucs[split] = accuracy(y, pred), roc_auc(y, score)
        if split in ("test_in", "test_out"):
            for key, value in zip(("y", "pred", "score"), (y, pred, score)):
                joined[key].append(value)
    if len(joined["y"]) == 2:
        y, pred, score = (np.concatenate(joined[k]) for k in ("y", "pred", "score"))
        accs["test"], aucs["test"] = accuracy(y, pred), roc_auc(y, score)
    return accs, aucs


def json_safe(value):
    """NaN/inf -> None and numpy scalars -> Python, so metrics.json is strict JSON."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return None if not math.isfinite(float(value)) else float(value)
    return value


def write_json(path: Path, payload: dict) -> None:
    text = json.dumps(json_safe(payload), indent=2, sort_keys=True)
    atomic_write(Path(path), lambda tmp: tmp.write_text(text + "\n"))


def train_model(model_name: str, data, data_config: dict, model_config: dict, epochs: int, seed: int,
                out_dir: str | Path, *, batch_size: int = 12, lr: float = 1e-3, augment: bool = True,
                augment_min_scale: float = 0.8, progress: bool = True, num_threads: int | None = None,
                prepared: dict | None = None, eval_batch_size: int = 32, calibrate: bool = True,
                precise_bn: bool = True, decision: str = "calibrated") -> Path:
    """Train `model_name` on `data` (a dvs_sim TrafficLightData) and return the checkpoint path.

    data_config: from toolchain.preprocess.make_data_config (its modality must suit the model:
    cnn-rgb takes rgb, the others dvs). model_config: builder options (channels, hidden,
    vote_size, readout, plif, ...); the input geometry is filled in from the data.
    prepared: optional {split: (inputs [N, T, C, H, W], labels [N])} already made with
    data_config, so that several runs share one preparation.
    calibrate: spiking models only: scale the weight layers that feed LIF neurons without a BN
    so that their output on the first training batch has std 1 (the threshold); see
    toolchain.models.snn.calibrate_input_scale.
    precise_bn: before each evaluation, set the BN running statistics to their exact values on the
    (un-augmented) training inputs; see recompute_bn_statistics.
    decision: spiking models: "calibrated" chooses the decision margin on the train split after
    every epoch (toolchain.decision; the final one is saved in the model config and exported);
    "argmax" keeps margin 1, most spikes wins and a tie says stop.
    """
    kind = model_kind(model_name)
    wants = "rgb" if model_name == "cnn-rgb" else "dvs"
    if data_config["modality"] != wants:
        raise ToolchainError(f"model {model_name!r} takes {wants} input, but the data config prepares "
                             f"{data_config['modality']}")
    if decision not in DECISIONS:
        raise ToolchainError(f"unknown decision rule {decision!r}; choose one of {', '.join(DECISIONS)}")
    if epochs < 1 or batch_size < 1 or not lr > 0:
        raise ToolchainError(f"epochs, batch size and learning rate must be positive "
                             f"(got {epochs}, {batch_size}, {lr})")
    if num_threads:
        torch.set_num_threads(int(num_threads))
    if prepared is None:
        prepared = prepare_all(data, data_config, EVAL_SPLITS)
    x_train, y_train = prepared["train"]
    if len(x_train) == 0:
        raise ToolchainError(f"{data_config['source']}: the train split has no samples")

    seed_everything(seed)
    config = complete_model_config(model_name, model_config, x_train.shape[1:])
    model = build_model(config)
    order_rng = np.random.default_rng(seed)
    if calibrate and kind == "spiking" and hasattr(model, "net"):
        from toolchain.models.snn import calibrate_input_scale
        first = np.sort(np.random.default_rng(seed).permutation(len(x_train))[:max(batch_size, 32)])
        calibrate_input_scale(model, torch.from_numpy(x_train[first]))
    optimizer = torch.optim.Adam(model.parameters(), lr=lr)
    augment_rng = torch.Generator().manual_seed(seed + 1)
    binary_input = data_config.get("encoding") == "binary"
    calibrating = kind == "spiking" and decision == "calibrated"

    from tqdm import tqdm
    batches_per_epoch = math.ceil(len(x_train) / batch_size)
    bar = tqdm(total=epochs * batches_per_epoch, desc=f"train {model_name}", unit="batch",
               disable=not progress, leave=False)
    history: list[dict] = []
    try:
        for epoch in range(1, epochs + 1):
            model.train()
            started = time.perf_counter()
            losses = []
            order = order_rng.permutation(len(x_train))
            for start in range(0, len(x_train), batch_size):
                idx = np.sort(order[start:start + batch_size])
                xb = torch.from_numpy(x_train[idx])
                yb = torch.from_numpy(y_train[idx])
                if augment:
                    xb = random_crop_resize(xb, augment_rng, augment_min_scale, binary=binary_input)
                loss = loss_fn(kind, model(xb), yb)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
                losses.append(float(loss.detach()))
                bar.update(1)
            train_seconds = time.perf_counter() - started
            if precise_bn:
                recompute_bn_statistics(model, x_train, eval_batch_size)
            accs, aucs = epoch_scores(model, prepared, eval_batch_size, calibrate_decision=calibrating)
            history.append({"epoch": epoch, "loss": float(np.mean(losses)), "accuracy": accs, "auc": json_safe(aucs),
                            "train_seconds_measured": train_seconds})
            bar.set_postfix(epoch=epoch, loss=f"{np.mean(losses):.4f}", train=f"{accs['train']:.3f}",
                            test=f"{accs.get('test', float('nan')):.3f}")
    finally:
        bar.close()

    final = evaluate_prepared(model, prepared, eval_batch_size)
    if kind == "spiking":
        config["decision_margin"] = int(model.decision_margin)
    train_config = {"epochs": epochs, "batch_size": batch_size, "lr": lr, "optimizer": "adam",
                    "augment": augment, "augment_min_scale": augment_min_scale,
                    "loss": "mse-rate" if kind == "spiking" else "bce",
                    "calibrate": bool(calibrate and kind == "spiking"), "precise_bn": bool(precise_bn),
                    "decision": decision if kind == "spiking" else "logit>0",
                    "num_threads": torch.get_num_threads()}
    checkpoint = Checkpoint(model_name=model_name, model_config=config, data_config=dict(data_config),
                            seed=int(seed), state_dict={k: v.detach().clone() for k, v in model.state_dict().items()},
                            metrics=json_safe(final), history=history, train_config=train_config)
    out_dir = Path(out_dir)
    path = save_checkpoint(checkpoint, out_dir / CHECKPOINT_NAME)
    write_json(out_dir / METRICS_NAME, {"model_name": model_name, "seed": seed, "model_config": config,
                                        "data_config": data_config, "train_config": train_config,
                                        "metrics": final, "history": history})
    chance = final.get("test", {}).get("always_stop_accuracy")
    plot_curves(history, out_dir / CURVES_NAME, f"{model_name} on {Path(str(data_config['source'])).name}",
                chance=chance)
    return path
