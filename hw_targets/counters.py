"""One counter record that every target (Loihi, TrueNorth, CPU/GPU baselines) fills and the report reads.

Counts are per inference (one sample), averaged over the samples simulated. Energy and latency
are `Figure`s that always say whether they were measured or modelled, in which unit, and where
their constants come from.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

SCHEMA = "snn-deploy/counters/v1"

Kind = Literal["measured", "modelled"]


@dataclass(frozen=True)
class Figure:
    """A number with its unit, whether it was measured or modelled, and its source."""

    value: float
    unit: str
    kind: Kind
    source: str
    breakdown: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in ("measured", "modelled"):
            raise ValueError(f"Figure.kind must be 'measured' or 'modelled', got {self.kind!r}")


@dataclass
class LayerCounts:
    """What one layer did per inference. Fields a target does not have stay 0."""

    name: str
    neurons: int = 0
    synapses: int = 0              # stored connections (crossbar points, weights)
    synaptic_ops: float = 0.0      # synapses reached by spikes (SNN) ...
    macs: float = 0.0              # ... or multiply-accumulates (dense CNN on CPU/GPU)
    acs: float = 0.0               # accumulates (spike-driven additions)
    spikes_out: float = 0.0
    neuron_updates_active: float = 0.0
    neuron_updates_inactive: float = 0.0
    hops: float = 0.0
    cores: int = 0
    energy_j: float = 0.0          # modelled, same preset as the record's energy


@dataclass
class CounterRecord:
    """Per-inference counters of one model on one target (schema `snn-deploy/counters/v1`)."""

    target: str                    # "loihi", "truenorth", "cpu-onnxruntime", "cpu-torch", "cuda-torch"
    model: str
    samples: int
    timesteps: int
    layers: list[LayerCounts]
    energy: Figure | None = None
    latency: Figure | None = None
    preset: str = ""
    resources: dict[str, float] = field(default_factory=dict)   # cores, chips, bytes of weights ...
    accuracy: dict[str, float] = field(default_factory=dict)    # split -> accuracy on this target
    extra: dict = field(default_factory=dict)

    def totals(self) -> dict[str, float]:
        keys = ("synaptic_ops", "macs", "acs", "spikes_out", "neuron_updates_active",
                "neuron_updates_inactive", "hops")
        return {k: float(sum(getattr(layer, k) for layer in self.layers)) for k in keys}

    def to_dict(self) -> dict:
        data = asdict(self)
        data["schema"] = SCHEMA
        data["totals"] = self.totals()
        return data

    def write_json(self, path: str | Path) -> Path:
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=2, sort_keys=True))
        tmp.replace(path)
        return path

    @classmethod
    def from_dict(cls, data: dict) -> "CounterRecord":
        if data.get("schema") != SCHEMA:
            raise ValueError(f"not a counter record: schema {data.get('schema')!r}, expected {SCHEMA!r}")
        fields = {k: v for k, v in data.items() if k not in ("schema", "totals")}
        fields["layers"] = [LayerCounts(**layer) for layer in fields["layers"]]
        for key in ("energy", "latency"):
            if fields.get(key) is not None:
                fields[key] = Figure(**fields[key])
        return cls(**fields)

    @classmethod
    def read_json(cls, path: str | Path) -> "CounterRecord":
        return cls.from_dict(json.loads(Path(path).read_text()))
