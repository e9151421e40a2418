"""`hinflow run` end to end on a tiny budget: every stage runs, a second call reuses what exists."""
import json
import subprocess
import sys

import pytest
import torch

from conftest import copy_root

pytestmark = [pytest.mark.sim, pytest.mark.e2e]

# the tiny preset's data and planner (the shared root's), a longer online phase
TINY = ["--preset", "tiny", "--online-steps", "60", "--online-eval-every", "1000", "--threads", "1",
        "--demo-fraction", "0.5", "--seed", "1"]  # seed 0 is the shared root's own run


def _run(root, method: str, *extra) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hinflow.cli", "run", "--task", "maniskill/place-sphere", "--method",
                           method, "--root", str(root), *TINY, *extra], capture_output=True, text=True, timeout=900)


def run_tiny(root, method: str) -> tuple:
    """`hinflow run` on the tiny budget; returns the run folder and its summary."""
    r = _run(root, method)
    assert r.returncode == 0, r.stderr[-3000:]
    run_dir = root / "runs" / "place-sphere" / f"{method}_seed1"
    return run_dir, json.loads((run_dir / "summary.json").read_text())


def test_run_hinflow_end_to_end_then_reuse_for_bc_and_online_vpt(tmp_path, place_sphere_env, tiny_run_root):
    from test_agent import assert_acts_like_its_evaluation, observations

    copy_root(tiny_run_root, tmp_path)  # its data and planner (the fixture checks the stages that made them)
    run_dir, s = run_tiny(tmp_path, "hinflow")
    assert set(s["stage_s"]) == {"pretrain", "online", "evaluate"}
    assert s["online"]["env_steps"] == 60 and s["eval"]["episodes"] == 1
    for f in ("online/success_curve.png", "online/eval.csv", "online/metrics.csv", "eval/episodes.csv",
              "eval/rollout_seed0.mp4", "pretrain/policy.pt", "online/policy.pt"):
        assert (run_dir / f).exists(), f
    # the run's deployable agent: the online policy and the planner, loaded in a fresh process with no training code
    assert s["agent"] == str(run_dir / "agent")
    size = json.loads((run_dir / "agent" / "config.json").read_text())["env_image_size"]
    (tmp_path / "acting").mkdir()
    assert_acts_like_its_evaluation(run_dir / "agent", run_dir / "online" / "policy.pt", place_sphere_env,
                                    observations(place_sphere_env, size), tmp_path / "acting")
    online_ck = torch.load(run_dir / "online" / "checkpoint.pt", weights_only=False)
    assert s["budget"]["demo_fraction"] == 0.5 and online_ck["config"]["demo_fraction"] == 0.5  # the override arrives
    # BC reuses the collected data and needs no planner; nothing is collected twice
    _, s = run_tiny(tmp_path, "bc")
    assert set(s["stage_s"]) == {"pretrain", "evaluate"}
    # demos labelled with 1 query-point set are not silently reused by a run that wants another count
    r = _run(tmp_path, "bc", "--point-sets", "2", "--seed", "2")
    assert r.returncode == 2 and "query-point sets per step, not 2" in r.stderr, r.stderr
    assert not (tmp_path / "runs" / "place-sphere" / "bc_seed2").exists()
    # Online VPT on the same data: its own pretraining and online phase, no planner
    run_dir, s = run_tiny(tmp_path, "online-vpt")
    assert set(s["stage_s"]) == {"online-vpt", "evaluate"}
    assert s["online"]["env_steps"] == 60 and [h["env_steps"] for h in s["online"]["history"]] == [0, 60]
    assert (run_dir / "online" / "idm.pt").exists() and (run_dir / "eval" / "episodes.csv").exists()
    # an Online VPT stage stopped after its last iteration's checkpoint is continued, not started again
    (run_dir / "online" / "summary.json").unlink()
    r = _run(tmp_path, "online-vpt")
    assert r.returncode == 0 and "[online-vpt] resumed at 60 env steps" in r.stdout, r.stderr[-3000:]
    assert json.loads((run_dir / "summary.json").read_text())["online"]["history"] == s["online"]["history"]
