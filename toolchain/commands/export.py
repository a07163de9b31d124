"""`snn-deploy export`: checkpoint or .nir file -> an export directory for one target.

The directory holds graph.nir (the validated NIR graph), export.json (what was exported,
from where, with which dt / timesteps / vote_size, and a summary of nodes, shapes and
parameter counts), summary.txt (the same as a table) and whatever the target's exporter
writes. It is built in a temporary sibling and renamed into place, so it is complete or
absent; an existing directory is replaced only with --force, and only once the new one is done.
"""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

from toolchain.errors import ToolchainError

# Target name -> "module:function" with export_target(graph, out_dir, info) -> dict, imported lazily.
# None: NIR only (graph.nir, export.json, summary.txt).
TARGET_EXPORTERS: dict[str, str | None] = {
    "nir": None,
    "loihi": "hw_targets.loihi.export:export_target",
    "truenorth": "hw_targets.truenorth.export:export_target",
}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export", help="export a trained spiking model (or a .nir file) for a target",
        description=("Turn a checkpoint (or any .nir file, validated on reading) into an export directory: "
                     "graph.nir with BatchNorm folded and SpikingJelly's LIF mapped exactly onto NIR's LIF "
                     "for the stated dt, export.json, summary.txt and the target's own files. The directory "
                     "is written atomically and an existing one is replaced only with --force."),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("source", help="checkpoint.pt written by `snn-deploy train`, or a .nir file")
    p.add_argument("--target", choices=sorted(TARGET_EXPORTERS), default="nir",
                   help="what to export for")
    p.add_argument("--out", required=True, help="export directory to create")
    p.add_argument("--force", action="store_true", help="replace an existing --out directory")
    p.add_argument("--dt", type=float, default=None,
                   help="seconds per timestep written into the NIR graph (checkpoints only; default 1e-3)")
    p.add_argument("--chips", type=int, default=None,
                   help="chips the target may use (loihi, truenorth); a network that needs more is an error")
    p.set_defaults(func=run)


def load_target_exporter(target: str):
    """The target's export_target function, or None for "nir"; ToolchainError if unavailable."""
    if target not in TARGET_EXPORTERS:
        raise ToolchainError(f"unknown target {target!r}; choose one of {', '.join(sorted(TARGET_EXPORTERS))}")
    dotted = TARGET_EXPORTERS[target]
    if dotted is None:
        return None
    module_name, _, func_name = dotted.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and module_name.startswith(exc.name):
            raise ToolchainError(f"target {target!r} is not available in this build: module {module_name} "
                                 "does not exist yet (use --target nir)") from None
        raise
    func = getattr(module, func_name, None)
    if func is None:
        raise ToolchainError(f"target {target!r}: {module_name} has no function {func_name}")
    return func


def resolve_source(source: str | Path, dt: float | None = None):
    """(graph, info) from a checkpoint or a .nir file."""
    from hw_targets.nir_io import graph_metadata, load_graph
    from hw_targets.readout import margin_of

    path = Path(source)
    if not path.exists():
        raise ToolchainError(f"{path} does not exist")
    if path.suffix.lower() == ".nir" or _is_hdf5(path):
        if dt is not None:
            raise ToolchainError("--dt applies to checkpoints; a .nir file states its own dt")
        graph = load_graph(path, isolate=True)  # a file from elsewhere must not crash the CLI
        meta = graph_metadata(graph)
        info = {"source": str(path), "model_name": meta.get("model_name"), "data_config": None,
                "dt": meta.get("dt"), "timesteps": meta.get("timesteps"), "vote_size": meta.get("vote_size"),
                "input_encoding": meta.get("input_encoding"), "readout": meta.get("readout", "all"),
                "decision_margin": margin_of(meta)}
        return graph, info
    from toolchain.nir_export import DEFAULT_DT, export_checkpoint
    return export_checkpoint(path, dt=DEFAULT_DT if dt is None else dt)


def _is_hdf5(path: Path) -> bool:
    try:
        with open(path, "rb") as handle:
            return handle.read(8) == b"\x89HDF\r\n\x1a\n"
    except OSError:
        return False


def summary_text(info: dict, summary: dict) -> str:
    from tabulate import tabulate

    rows = [[n["name"], n["type"], "x".join(map(str, n["input_shape"])), "x".join(map(str, n["output_shape"])),
             n["parameters"]] for n in summary["nodes"]]
    head = [f"target: {info['target']}", f"source: {info['source']}",
            f"model: {info.get('model_name') or 'unknown'}", f"dt: {info.get('dt')} s per step",
            f"timesteps: {info.get('timesteps')}", f"vote_size: {info.get('vote_size')}",
            f"nodes: {summary['n_nodes']}, edges: {summary['n_edges']}, parameters: {summary['parameters']}, "
            f"neurons: {summary['neurons']}"]
    table = tabulate(rows, headers=["node", "type", "input", "output", "parameters"])
    return "\n".join(head) + "\n\n" + table + "\n"


def export(source: str | Path, target: str, out: str | Path, force: bool = False,
           dt: float | None = None, chips: int | None = None) -> dict:
    """Build the export directory `out`; return the content of export.json."""
    from hw_targets.nir_io import graph_summary, save_graph
    from toolchain.export_dir import atomic_directory, check_target

    out = Path(out)
    if chips is not None and chips < 1:
        raise ToolchainError(f"--chips must be at least 1, got {chips}")
    check_target(out, force)                     # fail before any work
    exporter = load_target_exporter(target)
    graph, info = resolve_source(source, dt)
    info = dict(info, target=target)
    if chips is not None:
        info["chips"] = chips                    # read by the target exporter
    summary = graph_summary(graph)
    with atomic_directory(out, force) as tmp:
        save_graph(graph, tmp / "graph.nir")
        record = dict(info, summary=summary, files=["graph.nir", "export.json", "summary.txt"])
        if exporter is not None:
            target_summary = exporter(graph, tmp, dict(info))
            record["target_summary"] = target_summary
            record["files"] = sorted(p.name for p in tmp.iterdir()) + ["export.json", "summary.txt"]
        (tmp / "export.json").write_text(json.dumps(record, indent=2, default=_json_default) + "\n")
        (tmp / "summary.txt").write_text(summary_text(info, summary))
    return record


def _json_default(value):
    import numpy as np
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def run(args: argparse.Namespace) -> int:
    record = export(args.source, args.target, args.out, force=args.force, dt=args.dt, chips=args.chips)
    print(summary_text(record, record["summary"]), end="")
    target_summary = record.get("target_summary")
    if isinstance(target_summary, dict) and target_summary:
        # the scalar headline only; the full summary is in export.json
        brief = {k: v for k, v in target_summary.items() if isinstance(v, (str, int, float, bool))}
        print(f"\n{args.target}: " + ", ".join(f"{k}={v}" for k, v in brief.items())
              + " (full target summary in export.json)")
    print(f"\nwrote {args.out}/ ({', '.join(sorted(set(record['files'])))})")
    return 0
