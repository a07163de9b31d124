"""`simulate_dir`: run an exported TrueNorth folder on a batch of binary input spikes.

Used by `snn-deploy simulate DIR` when export.json names target "truenorth".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hw_targets import readout
from hw_targets.counters import CounterRecord
from hw_targets.errors import TargetError
from hw_targets.truenorth.chip import get_preset
from hw_targets.truenorth.config_io import read_network
from hw_targets.truenorth.cost import counter_record
from hw_targets.truenorth.export import CORES_FILE
from hw_targets.truenorth.simulator import CoreRun, CoreSimulator

BATCH = 8


def _check_inputs(inputs: np.ndarray, input_shape: tuple[int, ...]) -> np.ndarray:
    inputs = np.asarray(inputs)
    if inputs.ndim != 2 + len(input_shape) or tuple(inputs.shape[2:]) != tuple(input_shape):
        raise TargetError(f"inputs have shape {list(inputs.shape)}, the mapped network expects "
                          f"[N, T, {', '.join(map(str, input_shape))}]")
    if inputs.size and not np.isin(np.unique(inputs), (0, 1)).all():
        raise TargetError("TrueNorth inputs must be binary spikes (0/1); got other values "
                          "(use a binary input encoding)")
    return inputs.reshape(inputs.shape[0], inputs.shape[1], -1).astype(bool)


def simulate_dir(export_dir: Path, inputs: np.ndarray, labels: np.ndarray | None, preset: str | None = None,
                 progress: bool = True, seed: int = 0) -> tuple[CounterRecord, np.ndarray]:
    """inputs binary [N, T, C, H, W] -> (per-inference counters, predicted class int64 [N]).

    preset: "merolla2014" (default), "marginal", or a JSON file of EnergyPreset fields.
    record.extra["scores"] holds the per-sample drive-minus-stop vote rate.
    """
    export_dir = Path(export_dir)
    energy = get_preset(preset)
    net, info = read_network(export_dir / CORES_FILE)
    x = _check_inputs(inputs, net.input_shape)
    if 2 * net.vote_size != net.layer_sizes[-1]:
        raise TargetError(f"last layer {net.layer_names[-1]!r} has {net.layer_sizes[-1]} neurons; the readout "
                          f"needs 2 classes x vote_size {net.vote_size}")
    n, t_steps = x.shape[:2]
    sim = CoreSimulator(net, seed=seed)
    mode = str(info.get("readout", "all"))
    margin = readout.margin_of(info)
    totals: CoreRun | None = None
    preds = np.zeros(n, np.int64)
    scores = np.zeros(n, np.float64)
    starts = range(0, n, BATCH)
    if progress:
        from tqdm import tqdm
        starts = tqdm(starts, desc="truenorth simulate", unit="batch", leave=False)
    for start in starts:
        run = sim.run(x[start:start + BATCH])
        spikes = run.output_spikes.transpose(1, 0, 2)              # [T, N, outputs]
        preds[start:start + BATCH] = readout.decide(spikes, net.vote_size, readout=mode, margin=margin)
        rates = readout.vote_rates(spikes, net.vote_size, readout=mode)
        scores[start:start + BATCH] = rates[:, 1] - rates[:, 0]
        if totals is None:
            totals = run
        else:
            for key in ("synaptic_events", "spikes", "hops", "neuron_updates_active", "neuron_updates"):
                setattr(totals, key, getattr(totals, key) + getattr(run, key))
            totals.host_packets += run.host_packets
            totals.saturations += run.saturations
    if totals is None:
        raise TargetError("no input samples to simulate")
    record = counter_record(net, totals, n, t_steps, energy, model=str(info.get("model", info.get("model_name", ""))))
    record.extra["scores"] = scores.tolist()          # drive-minus-stop vote rate, for AUC
    if labels is not None:
        labels = np.asarray(labels).reshape(-1)
        if labels.size != n:
            raise TargetError(f"{labels.size} labels for {n} samples")
        record.accuracy["simulator"] = float(np.mean(preds == labels))
    return record, preds
