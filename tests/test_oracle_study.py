"""The oracle-flow study's script (benchmarks/oracle_flows.py): what its results record of how they were made, and
its summary built from the experiment's cells (the scheduler is hinflow.pipeline.experiment's, tested there)."""
import importlib.util
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _study():
    sys.path.insert(0, str(BENCH))  # the script imports its neighbour _common
    spec = importlib.util.spec_from_file_location("oracle_flows", BENCH / "oracle_flows.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_cell_records_its_command_as_typed_from_the_repository_root_even_when_started_by_absolute_path(monkeypatch):
    _study()  # puts benchmarks/ on the path, as running a script there does
    import _common

    monkeypatch.setattr(sys, "argv", [str(BENCH / "oracle_flows.py"), "run", "--noise", "8", "--seeds", "0"])
    assert _common.command() == "python benchmarks/oracle_flows.py run --noise 8 --seeds 0"
    monkeypatch.setattr(sys, "argv", ["benchmarks/oracle_flows.py", "summary"])  # started from the root
    assert _common.command() == "python benchmarks/oracle_flows.py summary"


def test_the_summary_reads_every_cell_of_the_experiment_in_the_studys_terms():
    import json

    study = _study()
    exp_cells = sorted((study.REPO / "benchmarks" / "results" / "oracle_flows" / "cells").glob("*.json"))
    rows = [study._as_row(json.loads(p.read_text())) for p in exp_cells]
    assert rows and all(r["demos"] in (1, 5) and r["flow_noise_px"] in (0, 8, 16, 24) for r in rows)
    for r in rows:  # the paired outcomes are the ones the start and end success rates were read from
        assert r["success_pretrained"] == sum(r["outcomes_pretrained"].values()) / len(r["outcomes_pretrained"])
        assert r["success_online"] == sum(r["outcomes_online"].values()) / len(r["outcomes_online"])

