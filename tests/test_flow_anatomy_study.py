"""The start-of-online flow anatomy script (benchmarks/flow_anatomy_start.py): each row one stages probe, kept
once finished; the summary pairs every row with the first on the same seeds."""
import importlib.util
import json
import subprocess
import sys
from argparse import Namespace
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parent.parent / "benchmarks"


def _study(monkeypatch, tmp_path):
    sys.path.insert(0, str(BENCH))  # the script imports its neighbour _common
    spec = importlib.util.spec_from_file_location("flow_anatomy_start", BENCH / "flow_anatomy_start.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    monkeypatch.setattr(module, "OUT", tmp_path)
    monkeypatch.setattr(module, "REPO", tmp_path)
    return module


def _probe(successes: list[int], command: str) -> dict:
    stages = ["not reached", "reached, not lifted", "lifted, not over the bin", "over the bin, not placed", "success"]
    rows = [{"seed": s, "stage": "success" if ok else "not reached", "steps": 10} for s, ok in enumerate(successes)]
    counts = {st: sum(r["stage"] == st for r in rows) for st in stages}
    return {"probe": "stages", "date": "d", "git": "g", "command": command, "stages": stages,
            "results": [{"policy": "p", "episodes": len(rows), "first_seed": 0, "counts": counts, "per_episode": rows}]}


def test_the_summary_pairs_every_row_with_the_first(monkeypatch, tmp_path):
    study = _study(monkeypatch, tmp_path)
    rows = [["learned", "p.pt", "recorded"], ["hybrid", "p.pt", "hybrid:learned-third:0:h"]]
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "rows.json").write_text(json.dumps(rows))
    (tmp_path / "s" / "learned.json").write_text(json.dumps(_probe([1, 0, 0, 0, 1, 0], "a")))
    (tmp_path / "s" / "hybrid.json").write_text(json.dumps(_probe([1, 1, 1, 1, 0, 0], "b")))
    study.summary(Namespace(name="s"))
    out = json.loads((tmp_path / "s.json").read_text())
    first, second = out["rows"]
    assert first["vs_first_row"]["gained"] == first["vs_first_row"]["lost"] == 0
    assert second["success"] == 4 / 6 and second["planner"] == "hybrid:learned-third:0:h" and second["command"] == "b"
    assert (second["vs_first_row"]["gained"], second["vs_first_row"]["lost"]) == (3, 1)
    assert second["vs_first_row"]["sign_test_p"] == 0.625  # 3 gained, 1 lost: 2 * (1 + 4) / 16


def test_a_study_or_row_that_has_not_run_stops_the_summary_in_one_line(monkeypatch, tmp_path):
    r = subprocess.run([sys.executable, str(BENCH / "flow_anatomy_start.py"), "summary", "--name", "no-such-study"],
                       capture_output=True, text=True)
    assert r.returncode == 1 and r.stderr.strip().endswith("no study 'no-such-study' here (run it first)")
    assert len(r.stderr.strip().splitlines()) == 1
    study = _study(monkeypatch, tmp_path)
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "rows.json").write_text(json.dumps([["learned", "p.pt", "recorded"]]))
    with pytest.raises(SystemExit, match="row learned has not run"):
        study.summary(Namespace(name="s"))


def test_a_row_runs_the_stages_probe_with_its_planner_and_its_own_output():
    spec = importlib.util.spec_from_file_location("fa", BENCH / "flow_anatomy_start.py")
    sys.path.insert(0, str(BENCH))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    cmd = module.stages_command("p.pt", "hybrid:learned-wrist:0:h", 50, Path("o.json"))
    assert cmd[cmd.index("--planner") + 1] == "hybrid:learned-wrist:0:h" and cmd[cmd.index("--out") + 1] == "o.json"
    assert "--planner" not in module.stages_command("p.pt", "recorded", 50, Path("o.json"))
