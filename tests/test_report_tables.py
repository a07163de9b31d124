"""The report: every number printed traces back to the JSON file named in its row."""

import json

import pytest

from hw_targets.counters import CounterRecord, Figure, LayerCounts
from toolchain.errors import ToolchainError
from toolchain.metrics import classification_report
from toolchain.report.render import write_report


def _metrics(correct_in, correct_out):
    import numpy as np

    def split(n, correct):
        y = np.array([0, 1] * (n // 2))
        pred = y.copy()
        pred[: n - correct] = 1 - pred[: n - correct]
        report = classification_report(y, pred, pred.astype(float))
        report["always_stop_accuracy"] = 0.5
        return report

    return {"test_in": split(40, correct_in), "test_out": split(60, correct_out),
            "test": split(100, correct_in + correct_out)}


def _trained(run, model, metrics):
    folder = run / "train" / model
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps({"model_name": model, "seed": 0, "metrics": metrics,
                                                     "data_config": {"source": "x.h5"}, "history": []}))


def _record(target, model, energy_j, latency_s, kind, preset="", layers=2):
    return CounterRecord(
        target=target, model=model, samples=10, timesteps=4, preset=preset,
        layers=[LayerCounts(name=f"l{i}", neurons=100, neurons_hardware=100, synaptic_operations=1000.0 * (i + 1),
                            spikes_out=40.0 * (i + 1), energy_j=energy_j / layers) for i in range(layers)],
        energy=Figure(energy_j, "J", "modelled", "Davies et al. 2018, Table 2"),
        energy_compute_only=Figure(energy_j / 2, "J", "modelled", "Horowitz 2014"),
        latency=Figure(latency_s, "s", kind, "test machine"),
        accuracy={"test_in": 0.9, "test_out": 0.8, "test": 0.84}, resources={"cores": 3})


@pytest.fixture()
def run_dir(tmp_path):
    run = tmp_path / "run"
    _trained(run, "snn-deployable", _metrics(36, 45))
    _trained(run, "cnn-dvs", _metrics(40, 59))
    _trained(run, "cnn-rgb", _metrics(30, 30))
    (run / "simulate").mkdir()
    _record("loihi", "snn-deployable", 2e-6, 1e-4, "modelled", "davies2018").write_json(run / "simulate" / "a.json")
    (run / "baseline").mkdir()
    records = [_record("cpu-onnxruntime", "cnn-dvs", 5e-5, 2e-3, "measured").to_dict()]
    (run / "baseline" / "cnn-dvs.json").write_text(json.dumps(records))
    return run


def test_every_table_number_matches_its_source_file(run_dir):
    report = write_report(run_dir, run_dir / "report")
    tables = {t["key"]: t for t in json.loads((report.parent / "tables.json").read_text())}
    md = report.read_text()
    checked = 0
    for table in tables.values():
        source_col = table["headers"].index("source")
        for r, c, value in table["numeric"]:
            row = table["rows"][r]
            assert row[c] in md          # the printed cell is in the Markdown
            source = json.loads((run_dir / row[source_col]).read_text())
            header = table["headers"][c]
            if table["key"] == "accuracy" and header == "accuracy":
                split = {"in-domain": "test_in", "out-of-domain": "test_out", "all test": "test"}[row[2]]
                if "float" in row[1]:
                    assert value == source["metrics"][split]["accuracy"]
                else:
                    assert value == source["accuracy"][split]
                checked += 1
            if table["key"] == "energy" and header == "energy (uJ)":
                rec = CounterRecord.from_dict(source[0] if isinstance(source, list) else source)
                assert value == pytest.approx(rec.energy.value * 1e6)
                checked += 1
            if table["key"] == "operations" and header == "synaptic ops":
                rec = CounterRecord.from_dict(source[0] if isinstance(source, list) else source)
                assert value == rec.totals()["synaptic_operations"]
                checked += 1
    assert checked >= 9 + 2 + 2


def test_answers_are_derived_from_the_numbers(run_dir):
    md = write_report(run_dir, run_dir / "report").read_text()
    # cnn-dvs 59/60 vs snn 45/60 out of domain: intervals apart, so the CNN wins there.
    assert ("**Q1: Are SNNs better than CNNs on DVS data?** Mixed: in-domain: no significant difference; "
            "out-of-domain: cnn-dvs better.") in md
    # cnn-dvs vs cnn-rgb: 40/40 vs 30/40 and 59/60 vs 30/60 -> DVS better on both.
    assert "Yes: cnn-dvs beats cnn-rgb" in md
    # snn on loihi 2 uJ vs CNN 50 uJ with memory -> cheaper.
    assert "**Q3: Is the SNN more efficient than the CNN?** Yes" in md
    html = (run_dir / "report" / "report.html").read_text()
    assert "<table>" in html and "accuracy.png" in html
    assert (run_dir / "report" / "energy.png").read_bytes()[:4] == b"\x89PNG"


def test_report_is_regenerated_identically(run_dir):
    first = write_report(run_dir, run_dir / "r1").read_text()
    second = write_report(run_dir, run_dir / "r2").read_text()
    assert first == second


def test_empty_or_missing_run_dir_is_a_clear_error(tmp_path):
    with pytest.raises(ToolchainError, match="not found"):
        write_report(tmp_path / "nope", tmp_path / "out")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ToolchainError, match="nothing to report"):
        write_report(tmp_path / "empty", tmp_path / "out")
    assert not (tmp_path / "out").exists()
