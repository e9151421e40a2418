"""hinflow sweep on a local Ray instance, and hinflow report."""
import json

import numpy as np
import pytest

from hinflow.pipeline.run import RunConfig
from hinflow.pipeline.sweep import SweepConfig, parse_grid, set_field, sweep, sweep_configs
from hinflow.errors import HinflowError
from hinflow.pipeline.report import aligned


def test_grid_parsing_and_field_setting():
    assert parse_grid(["flow_len=4,8", "policy.dim=32,64"]) == [
        {"flow_len": "4", "policy.dim": "32"}, {"flow_len": "4", "policy.dim": "64"},
        {"flow_len": "8", "policy.dim": "32"}, {"flow_len": "8", "policy.dim": "64"}]
    rc = set_field(set_field(RunConfig(), "policy.dim", "32"), "flow_len", "4")
    assert rc.policy.dim == 32 and rc.flow_len == 4 and RunConfig().policy.dim == 64
    with pytest.raises(HinflowError, match="unknown config field 'policy.nope'"):
        set_field(RunConfig(), "policy.nope", "1")
    with pytest.raises(HinflowError, match="expected a int"):
        set_field(RunConfig(), "seed", "x")
    runs = sweep_configs(SweepConfig(methods=("bc",), seeds=(0, 1), grid=("flow_len=4,8",)), threads=1)
    assert [(r.seed, r.flow_len, r.tag) for r in runs] == [(0, 4, "flow_len=4"), (0, 8, "flow_len=8"),
                                                           (1, 4, "flow_len=4"), (1, 8, "flow_len=8")]


def test_curves_with_different_eval_schedules_align_on_env_steps():
    steps, y = aligned([[(0, 0.0), (100, 1.0)], [(0, 0.0), (50, 0.5), (100, 0.5)]], 100)
    assert steps.tolist() == [0, 50, 100]
    assert np.allclose(y, [[0, 0.5, 1.0], [0, 0.5, 0.5]])


@pytest.mark.e2e
def test_a_sweep_on_local_ray_runs_side_by_side_then_skips_finished_runs(tmp_path, tiny_run_root):
    from conftest import copy_root

    import shutil

    copy_root(tiny_run_root, tmp_path)  # the tiny preset's data and planner
    shutil.rmtree(tmp_path / "runs")  # but not its run: the sweep makes its own
    cfg = SweepConfig(methods=("bc",), seeds=(0, 1), root=tmp_path, preset="tiny", workers=2)
    s = sweep(cfg)
    assert [r["status"] for r in s["runs"]] == ["done"] * 2, s["failed"]
    runs = sorted(p.parent.name for p in (tmp_path / "runs").rglob("summary.json") if p.parent.parent.name == "place-sphere")
    assert runs == ["bc_seed0", "bc_seed1"]
    assert all((tmp_path / "runs" / "place-sphere" / r / "run.log").exists() for r in runs)
    table = (tmp_path / "report" / "table.md").read_text().strip().splitlines()
    assert len(table) == 2 + 1 and "n=2" in table[2]  # header, rule, one row per method (2 seeds each)
    assert (tmp_path / "report" / "curves_maniskill_place-sphere.png").exists()
    rep = json.loads((tmp_path / "report" / "report.json").read_text())
    assert len(rep["runs"]) == 2

    again = sweep(cfg)
    assert [r["status"] for r in again["runs"]] == ["skipped (finished before)"] * 2


def test_a_failed_run_is_reported_and_does_not_stop_the_others(tmp_path, monkeypatch):
    from hinflow.pipeline import sweep as sweep_mod

    calls = []

    def fake_run(rc):
        calls.append(rc.seed)
        if rc.seed == 0:
            raise RuntimeError("boom")
        return {"eval": {"success_rate": 0.5}, "wall_s": 1.0}

    monkeypatch.setattr(sweep_mod, "run", fake_run)
    rc0, rc1 = sweep_configs(SweepConfig(methods=("bc",), seeds=(0, 1), root=tmp_path), threads=1)
    r0, r1 = sweep_mod._run_logged(rc0), sweep_mod._run_logged(rc1)
    assert r0["status"] == "failed" and "boom" in r0["error"] and "RuntimeError: boom" in open(r0["log"]).read()
    assert r1["status"] == "done" and calls == [0, 1]
