"""Report tables built from collected run data; every row names the file its numbers came from."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from toolchain.report.collect import Record, RunData

SPLIT_NAMES = {"train": "train", "test_in": "in-domain", "test_out": "out-of-domain", "test": "all test"}
REPORT_SPLITS = ("test_in", "test_out", "test")


def fmt(value, digits: int = 4) -> str:
    """Numbers in the report: 4 significant digits, so a reader (and the test) can trace them."""
    if value is None:
        return "n/a"
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, int):
        return str(value)
    value = float(value)
    if math.isnan(value):
        return "n/a"
    if value == 0:
        return "0"
    if 1e3 <= abs(value) < 1e9:
        return str(int(round(value)))
    return f"{value:.{digits}g}"


@dataclass
class Table:
    key: str
    title: str
    headers: list[str]
    rows: list[list[str]]
    note: str = ""
    numeric: dict[tuple[int, int], float] = field(default_factory=dict)   # (row, col) -> exact value


def _add(table: Table, cells: list) -> None:
    """Append a row, remembering the exact value behind each numeric cell."""
    row = []
    for col, cell in enumerate(cells):
        if isinstance(cell, (int, float)) and not isinstance(cell, bool):
            table.numeric[(len(table.rows), col)] = float(cell)
            row.append(fmt(cell))
        else:
            row.append("n/a" if cell is None else str(cell))
    table.rows.append(row)


def accuracy_table(run: RunData) -> Table:
    table = Table("accuracy", "Accuracy per model and platform",
                  ["model", "platform", "split", "accuracy", "95 % CI low", "95 % CI high", "F1", "ROC AUC",
                   "always stop", "samples", "source"],
                  [], note="Float models evaluated in eval mode by toolchain.evaluate; on-target accuracy from the "
                           "integer simulators on the same prepared input. 95 % CI: Wilson score interval.")
    for t in run.trained:
        for split in REPORT_SPLITS:
            m = t.metrics.get(split)
            if not m:
                continue
            ci = m.get("accuracy_ci95") or [None, None]
            _add(table, [t.model, "float (torch)", SPLIT_NAMES[split], m["accuracy"], ci[0], ci[1], m.get("f1"),
                         m.get("auc"), m.get("always_stop_accuracy"), m.get("samples"), t.source])
    for r in run.simulated:
        rec = r.record
        detail = rec.metrics
        for split in REPORT_SPLITS:
            if split not in rec.accuracy and split not in detail:
                continue
            m = detail.get(split, {})
            ci = m.get("accuracy_ci95") or [None, None]
            _add(table, [rec.model, f"{rec.target} (simulated)", SPLIT_NAMES[split],
                         m.get("accuracy", rec.accuracy.get(split)), ci[0], ci[1], m.get("f1"), m.get("auc"),
                         m.get("always_stop_accuracy"), m.get("samples"), r.source])
    return table


def compute_only_j(rec) -> float | None:
    """The compute-only share of a record's modelled energy (CPU/GPU baselines), if it has one."""
    if rec.energy is None or rec.energy_compute_only is None:
        return None
    return float(rec.energy_compute_only.value)


def _records(run: RunData) -> list[Record]:
    return [*run.simulated, *run.baselines]


def operations_table(run: RunData) -> Table:
    table = Table("operations", "Operations per inference (counted)",
                  ["target", "model", "timesteps", "synaptic ops", "MACs", "ACs", "spikes", "neuron updates",
                   "hops", "cores", "source"], [],
                  note="Counted by the simulators (spike-driven synaptic operations, neuron updates, routing hops) "
                       "and by the baselines' operation counter (MACs of the dense CNN, ACs of the spike-driven "
                       "float SNN). Per inference = per sample, averaged over the samples run.")
    for r in _records(run):
        rec, tot = r.record, r.record.totals()
        _add(table, [rec.target, rec.model, rec.timesteps, tot["synaptic_operations"], tot["effective_macs"], tot["effective_acs"],
                     tot["spikes_out"], tot["membrane_updates_active"] + tot["membrane_updates_inactive"],
                     tot["hops"], rec.resources.get("cores"), r.source])
    return table


def energy_table(run: RunData) -> Table:
    table = Table("energy", "Energy and latency per inference",
                  ["target", "model", "preset", "energy (uJ)", "energy kind", "compute only (uJ)",
                   "with memory (uJ)", "latency (ms)", "latency kind", "energy source", "latency source", "source"],
                  [], note="'modelled' = counts x published per-operation figures (source column); "
                           "'measured' = wall-clock time on the machine named in the source column.")
    for r in _records(run):
        rec = r.record
        e, lat = rec.energy, rec.latency
        compute = compute_only_j(rec)
        memory = e.value if e is not None and compute is not None else None
        _add(table, [rec.target, rec.model, rec.preset or "-",
                     e.value * 1e6 if e else None, e.kind if e else None,
                     compute * 1e6 if compute is not None else None,
                     memory * 1e6 if memory is not None else None,
                     lat.value * 1e3 if lat else None, lat.kind if lat else None,
                     e.source if e else None, lat.source if lat else None, r.source])
    return table


def layer_table(run: RunData) -> Table:
    table = Table("layers", "Per-layer counts and modelled energy",
                  ["target", "preset", "model", "layer", "neurons", "hardware neurons", "synaptic ops", "MACs",
                   "spikes", "spike rate (per neuron per step)", "cores", "energy (uJ)", "source"], [],
                  note="Neurons are the model's; hardware neurons include the copies a chip makes of them "
                       "(TrueNorth), and spikes are the hardware's. Spike rate = spikes per inference / (hardware "
                       "neurons x timesteps). Energy is modelled with the record's preset.")
    # Layers that did nothing countable (reshapes, activations folded into counts elsewhere) are left out.
    for r in [*run.simulated, *run.baselines_per_model()]:
        rec = r.record
        for layer in rec.layers:
            if not (layer.neurons or layer.synaptic_operations or layer.effective_macs or layer.effective_acs or layer.spikes_out):
                continue
            _add(table, [rec.target, rec.preset or "-", rec.model, layer.name, layer.neurons, layer.neurons_hardware,
                         layer.synaptic_operations, layer.effective_macs, layer.spikes_out, layer.spike_rate(rec.timesteps),
                         layer.cores, layer.energy_j * 1e6, r.source])
    return table


def data_table(run: RunData) -> Table | None:
    if run.data_stats is None:
        return None
    source, stats = run.data_stats
    table = Table("data", f"Data: {stats.get('source', '?')}",
                  ["split", "samples", "drive", "stop", "events per sample", "events per pixel per observation",
                   "ON/OFF ratio", "source"], [])
    for split, s in stats.get("splits", {}).items():
        _add(table, [SPLIT_NAMES.get(split, split), s["samples"], s["drive"], s["stop"],
                     s["events_per_sample_mean"], s["events_per_pixel_per_observation"], s["on_off_ratio"], source])
    return table


def targets_table(run: RunData) -> Table:
    """The presets of every simulated target and where their figures come from (hw_targets.registry)."""
    from hw_targets.registry import targets

    registered = targets()
    table = Table("targets", "Hardware targets and their cost presets",
                  ["target", "preset", "used here", "figures from", "source"], [],
                  note="Every energy and latency figure of a chip is modelled: counts x the preset's per-operation "
                       "figures. `snn-deploy targets` lists the chips' limits and the publications behind them.")
    used = {(r.record.target, r.record.preset) for r in run.simulated}
    for name in sorted({target for target, _ in used}):
        target = registered.get(name)
        for preset_name, preset in (target.presets.items() if target else ()):
            _add(table, [name, preset_name, "yes" if (name, preset_name) in used else "no", preset.source,
                         "snn-deploy targets"])
    return table


def all_tables(run: RunData) -> list[Table]:
    tables = [data_table(run), accuracy_table(run), operations_table(run), energy_table(run), layer_table(run),
              targets_table(run)]
    return [t for t in tables if t is not None and t.rows]
