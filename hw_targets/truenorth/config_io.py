"""The core configuration file `truenorth_cores.json.gz` (gzip-ed JSON, schema snn-deploy/truenorth-cores/v1).

Flat arrays over used axons [A] and hardware neurons [M] (the same fields as
`mapping.CoreNetwork`, documented in docs/truenorth.md); the crossbar is stored in CSR form
(row = axon, `crossbar_indptr` [A + 1], `crossbar_neurons`). Written atomically.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import os
import tempfile
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from hw_targets.errors import TargetError
from hw_targets.truenorth.chip import TrueNorthChip
from hw_targets.truenorth.mapping import CoreNetwork
from hw_targets.truenorth.neuron import NeuronParams

SCHEMA = "snn-deploy/truenorth-cores/v1"
ARRAYS = ("core_layer", "core_xy", "axon_core", "axon_slot", "axon_type", "neuron_core", "neuron_slot",
          "neuron_layer", "neuron_logical", "neuron_copy", "neuron_weights", "dest_axon", "dest_output",
          "dest_delay", "host_input", "host_axon", "bias_axon", "bias_layer")


def network_to_dict(net: CoreNetwork, info: dict | None = None) -> dict:
    data = {"schema": SCHEMA, "chip": dataclasses.asdict(net.chip), "chips": net.chips,
            "layer_names": net.layer_names, "layer_sizes": net.layer_sizes,
            "input_shape": list(net.input_shape), "timesteps": net.timesteps, "vote_size": net.vote_size,
            "layer_stats": net.layer_stats, "info": info or {}}
    for key in ARRAYS:
        data[key] = np.asarray(getattr(net, key)).tolist()
    data["params"] = {k: np.asarray(getattr(net.params, k)).astype(np.int64).tolist()
                      for k in NeuronParams.__dataclass_fields__}
    cb = net.crossbar.tocsr()
    cb.sort_indices()
    data["crossbar_shape"] = list(cb.shape)
    data["crossbar_indptr"] = cb.indptr.tolist()
    data["crossbar_neurons"] = cb.indices.tolist()
    return data


def network_from_dict(data: dict, source: str = "core configuration") -> CoreNetwork:
    if data.get("schema") != SCHEMA:
        raise TargetError(f"{source}: schema {data.get('schema')!r}, expected {SCHEMA!r}")
    try:
        arrays = {k: np.asarray(data[k], dtype=np.int64) for k in ARRAYS}
        arrays["core_xy"] = arrays["core_xy"].reshape(-1, 2)
        arrays["neuron_weights"] = arrays["neuron_weights"].reshape(arrays["neuron_core"].size, -1)
        arrays["axon_type"] = arrays["axon_type"].astype(np.int8)
        p = data["params"]
        params = NeuronParams(**{k: np.asarray(p[k], dtype=bool if k in ("kappa", "leak_reversal", "stochastic_leak")
                                               else np.int64) for k in NeuronParams.__dataclass_fields__})
        params = dataclasses.replace(params, reset_mode=params.reset_mode.astype(np.int8))
        indptr = np.asarray(data["crossbar_indptr"], np.int64)
        cols = np.asarray(data["crossbar_neurons"], np.int64)
        crossbar = sp.csr_matrix((np.ones(cols.size, bool), cols, indptr), shape=tuple(data["crossbar_shape"]))
        return CoreNetwork(chip=TrueNorthChip(**data["chip"]), chips=int(data["chips"]),
                           layer_names=list(data["layer_names"]), layer_sizes=[int(s) for s in data["layer_sizes"]],
                           params=params, crossbar=crossbar, input_shape=tuple(data["input_shape"]),
                           timesteps=int(data["timesteps"]), vote_size=int(data["vote_size"]),
                           layer_stats=list(data["layer_stats"]), **arrays)
    except (KeyError, ValueError, TypeError) as exc:
        raise TargetError(f"{source}: malformed core configuration ({type(exc).__name__}: {exc})") from None


def write_json_atomic(path: Path, data: object) -> Path:
    """Compact JSON to `path` via a temp file and rename; gzip-ed when the name ends in .gz."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        text = json.dumps(data, separators=(",", ":")).encode()
        with os.fdopen(fd, "wb") as handle:
            handle.write(gzip.compress(text, compresslevel=6, mtime=0) if path.suffix == ".gz" else text)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)           # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def read_network(path: Path) -> tuple[CoreNetwork, dict]:
    path = Path(path)
    if not path.is_file():
        raise TargetError(f"{path}: no TrueNorth core configuration (run `snn-deploy export --target truenorth`)")
    try:
        raw = path.read_bytes()
        data = json.loads(gzip.decompress(raw) if path.suffix == ".gz" else raw)
    except (OSError, EOFError, json.JSONDecodeError) as exc:
        raise TargetError(f"{path}: cannot read core configuration ({exc})") from None
    return network_from_dict(data, str(path)), dict(data.get("info", {}))
