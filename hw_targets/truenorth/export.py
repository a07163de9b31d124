"""`export_target`: NIR graph -> TrueNorth core configuration + RANC files + summary in a folder.

Files written into out_dir (each atomically):
- truenorth_cores.json   the mapped network (schema snn-deploy/truenorth-cores/v1, docs/truenorth.md);
- ranc_config.json, ranc_input.json   the same cores in RANC's input format (no input packets
  beyond the bias schedule; `ranc.write_ranc(net, dir, sample)` adds a sample's packets);
- truenorth_summary.json  cores per layer and in total, copies, crossbar use, quantization.
graph.nir and export.json belong to the export command.

info keys read: "chips" (default 1), "ranc" (default True: write the RANC files), "model".
"""

from __future__ import annotations

from pathlib import Path

import nir

from hw_targets.truenorth.chip import DEFAULT_CHIP, TrueNorthChip
from hw_targets.truenorth.config_io import network_to_dict, write_json_atomic
from hw_targets.truenorth.mapping import CoreNetwork, map_network
from hw_targets.truenorth.quantize import describe, quantize_graph
from hw_targets.truenorth.ranc import write_ranc

CORES_FILE = "truenorth_cores.json"
SUMMARY_FILE = "truenorth_summary.json"


def build_network(graph: nir.NIRGraph, chips: int = 1, chip: TrueNorthChip = DEFAULT_CHIP) -> tuple[CoreNetwork, list[dict]]:
    """Quantize and map; returns the core network and the per-layer quantization report."""
    int_graph = quantize_graph(graph, chip)
    return map_network(int_graph, chip, chips=chips), describe(int_graph)


def export_target(graph: nir.NIRGraph, out_dir: Path, info: dict) -> dict:
    """Map `graph` onto TrueNorth cores and write the configuration; returns the summary dict."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    chips = int(info.get("chips", 1) or 1)
    net, quant = build_network(graph, chips=chips)
    keep = {k: info[k] for k in ("model", "model_name", "readout", "source") if k in info and
            isinstance(info[k], (str, int, float))}
    files = {"cores": CORES_FILE, "summary": SUMMARY_FILE}
    write_json_atomic(out_dir / CORES_FILE, network_to_dict(net, keep))
    if info.get("ranc", True):
        files.update(write_ranc(net, out_dir))
    summary = {"target": "truenorth", "files": files, **net.summary(), "quantization": quant,
               "timesteps": net.timesteps, "vote_size": net.vote_size,
               "ticks_per_inference": max(net.timesteps, 1) + net.depth - 1}
    write_json_atomic(out_dir / SUMMARY_FILE, summary)
    return summary
