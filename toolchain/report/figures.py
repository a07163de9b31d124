"""PNG figures of the report; each says what is measured and what is modelled, and from where."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dvs_sim.atomic import atomic_write  # noqa: E402
from toolchain.report.collect import RunData  # noqa: E402
from toolchain.report.tables import compute_only_j  # noqa: E402

FOOTNOTE_SIZE = 7


def _save(fig, path: Path, footnote: str) -> str:
    import textwrap

    width_in, height_in = fig.get_size_inches()
    lines = textwrap.wrap(footnote, width=int(width_in * 17)) or [""]
    fig.text(0.01, 0.005, "\n".join(lines), fontsize=FOOTNOTE_SIZE, ha="left", va="bottom")
    # Reserve the footnote's height (about 0.13 inch per line) below the axes.
    fig.tight_layout(rect=(0, min(0.5, (0.13 * len(lines) + 0.05) / height_in), 1, 1))
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110))
    finally:
        plt.close(fig)
    return path.name


def accuracy_figure(run: RunData, out: Path) -> str | None:
    entries = []
    for t in run.trained:
        entries.append((f"{t.model}\nfloat", t.metrics))
    for r in run.simulated:
        detail = r.record.metrics
        merged = {s: detail.get(s, {"accuracy": a}) for s, a in r.record.accuracy.items()}
        merged.update({s: m for s, m in detail.items() if s not in merged})
        if merged:
            entries.append((f"{r.record.model}\n{r.record.target}", merged))
    if not entries:
        return None
    metrics = [("in-domain acc.", "test_in", "accuracy"), ("out-of-domain acc.", "test_out", "accuracy"),
               ("F1 (all test)", "test", "f1"), ("AUC (all test)", "test", "auc")]
    fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(entries) + 2), 4))
    width = 0.8 / len(metrics)
    x = np.arange(len(entries))
    for k, (label, split, key) in enumerate(metrics):
        values = [float(m.get(split, {}).get(key) or np.nan) for _, m in entries]
        ax.bar(x + (k - 1.5) * width, values, width, label=label)
    chance = next((t.metrics.get("test", {}).get("always_stop_accuracy") for t in run.trained), None)
    if chance:
        ax.axhline(chance, color="k", ls="--", lw=0.8, label="always stop (all test)")
    ax.set_xticks(x, [e[0] for e in entries], fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("score")
    ax.set_title("Accuracy, F1 and AUC: float models and on-simulator")
    ax.legend(fontsize=7, ncol=3, loc="lower right")
    return _save(fig, out / "accuracy.png", "Measured on the run's test splits (float: torch eval mode; "
                                            "simulated: integer chip simulators).")


def _records(run: RunData):
    return [r.record for r in (*run.simulated, *run.baselines)]


def operations_figure(run: RunData, out: Path) -> str | None:
    recs = _records(run)
    if not recs:
        return None
    labels = [f"{r.model}\n{r.target}" for r in recs]
    keys = [("MACs", "effective_macs"), ("ACs", "effective_acs"), ("synaptic ops", "synaptic_operations")]
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(recs) + 2), 4))
    x = np.arange(len(recs))
    width = 0.8 / len(keys)
    for k, (label, key) in enumerate(keys):
        values = np.array([r.totals()[key] for r in recs], float)
        ax.bar(x + (k - 1) * width, np.where(values > 0, values, np.nan), width, label=label)
    ax.set_yscale("log")
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_ylabel("operations per inference")
    ax.set_title("Operations per inference (counted)")
    ax.legend(fontsize=7)
    return _save(fig, out / "operations.png", "Counted by the simulators and the baseline operation counter.")


def _per_model_records(run: RunData):
    """Simulator records, and one record per baseline model (its runtimes share counts and energy)."""
    return [r.record for r in (*run.simulated, *run.baselines_per_model())]


def energy_figure(run: RunData, out: Path) -> str | None:
    recs = [r for r in _per_model_records(run) if r.energy is not None]
    if not recs:
        return None
    labels = [f"{r.model}\n{r.target.split('-')[0] if r.target.startswith(('cpu', 'cuda')) else r.target}"
              f"\n{r.preset or ''}" for r in recs]
    total = np.array([r.energy.value for r in recs]) * 1e6
    compute = np.array([c if (c := compute_only_j(r)) is not None else np.nan for r in recs]) * 1e6
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(recs) + 2), 4))
    x = np.arange(len(recs))
    ax.bar(x - 0.2, total, 0.4, label="energy (with memory where modelled)")
    ax.bar(x + 0.2, compute, 0.4, label="compute only (baselines)")
    ax.set_yscale("log")
    ax.set_xticks(x, labels, fontsize=7)
    ax.set_ylabel("energy per inference (uJ, modelled)")
    ax.set_title("Energy per inference (modelled)")
    ax.legend(fontsize=7)
    sources = sorted({r.energy.source for r in recs})
    return _save(fig, out / "energy.png", "Modelled: counts x per-operation energy. Sources: " + "; ".join(sources))


def latency_figure(run: RunData, out: Path) -> str | None:
    recs = [r for r in _records(run) if r.latency is not None]
    if not recs:
        return None
    labels = [f"{r.model}\n{r.target}\n({r.latency.kind})" for r in recs]
    values = np.array([r.latency.value for r in recs]) * 1e3
    colours = ["tab:green" if r.latency.kind == "measured" else "tab:purple" for r in recs]
    fig, ax = plt.subplots(figsize=(max(6, 1.2 * len(recs) + 2), 4))
    ax.bar(np.arange(len(recs)), values, color=colours)
    ax.set_yscale("log")
    ax.set_xticks(np.arange(len(recs)), labels, fontsize=7)
    ax.set_ylabel("latency per inference (ms)")
    ax.set_title("Latency per inference (green: measured, purple: modelled)")
    sources = sorted({r.latency.source for r in recs})
    return _save(fig, out / "latency.png", "Sources: " + "; ".join(sources))


def layer_energy_figure(run: RunData, out: Path) -> str | None:
    recs = [r for r in _per_model_records(run) if r.energy is not None and any(layer.energy_j > 0 for layer in r.layers)]
    if not recs:
        return None
    fig, ax = plt.subplots(figsize=(max(6, 1.3 * len(recs) + 2), 4))
    for i, rec in enumerate(recs):
        bottom = 0.0
        for k, layer in enumerate(rec.layers):
            value = layer.energy_j * 1e6
            ax.bar(i, value, 0.6, bottom=bottom, color=plt.cm.tab20(k % 20),
                   label=layer.name if i == 0 else None)
            bottom += value
    ax.set_xticks(range(len(recs)), [f"{r.model}\n{r.target}\n{r.preset or ''}" for r in recs], fontsize=7)
    ax.set_ylabel("energy per inference (uJ, modelled)")
    ax.set_title("Per-layer energy breakdown (modelled)")
    ax.legend(fontsize=6, ncol=2)
    return _save(fig, out / "layer_energy.png", "Modelled with each record's preset; layer order bottom to top.")


def accuracy_energy_figure(run: RunData, out: Path) -> str | None:
    points = []
    trained = {t.model: t for t in run.trained}
    for rec in _records(run):
        if rec.energy is None:
            continue
        acc = rec.accuracy.get("test")
        if acc is None and rec.model in trained:
            acc = trained[rec.model].metrics.get("test", {}).get("accuracy")
        if acc is not None:
            points.append((rec.energy.value * 1e6, acc, f"{rec.model} / {rec.target} {rec.preset or ''}"))
    if not points:
        return None
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for e, a, label in points:
        ax.scatter(e, a)
        ax.annotate(label, (e, a), fontsize=6, xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("energy per inference (uJ, modelled)")
    ax.set_ylabel("accuracy, all test samples")
    ax.set_title("Accuracy against energy")
    return _save(fig, out / "accuracy_energy.png",
                 "Accuracy measured (on the simulator where simulated, else float); energy modelled.")


def spike_rate_figure(run: RunData, out: Path) -> str | None:
    # Presets change costs, not spikes: one panel per model and target, with its own layer names.
    recs, seen = [], set()
    for r in run.simulated:
        key = (r.record.model, r.record.target)
        if key not in seen and any(layer.neurons_hardware for layer in r.record.layers):
            seen.add(key)
            recs.append(r.record)
    if not recs:
        return None
    fig, axes = plt.subplots(1, len(recs), figsize=(4.5 * len(recs) + 1, 4), squeeze=False)
    for ax, rec in zip(axes[0], recs):
        layers = [layer for layer in rec.layers if layer.neurons_hardware]
        rates = [layer.spike_rate(rec.timesteps) for layer in layers]
        ax.plot(range(len(rates)), rates, marker="o")
        ax.set_xticks(range(len(layers)), [layer.name for layer in layers], fontsize=7, rotation=30)
        ax.set_title(f"{rec.model} on {rec.target}", fontsize=9)
        ax.set_ylabel("spikes per neuron per timestep")
    fig.suptitle("Spike rate per layer (counted on the simulators)")
    return _save(fig, out / "spike_rate.png", "Counted: spikes per inference / (hardware neurons x timesteps).")


FIGURES = (accuracy_figure, operations_figure, energy_figure, latency_figure, layer_energy_figure,
           accuracy_energy_figure, spike_rate_figure)


def all_figures(run: RunData, out: Path) -> list[str]:
    return [name for fn in FIGURES if (name := fn(run, out))]
