"""Ctrl-C during a training stage says where it stopped in one line, and `--resume` ends with the weights an
uninterrupted run ends with."""
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import pytest
import torch

from conftest import TINY_PLANNER, TINY_POLICY
from hinflow.errors import HinflowError



def _interrupt(argv: list[str], ready, timeout: float = 300) -> str:
    """Start `hinflow ARGV`, send it SIGINT (what Ctrl-C sends) once `ready()` holds; return its stderr."""
    proc = subprocess.Popen([sys.executable, "-m", "hinflow.cli", *argv], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.time() + timeout
    while not ready() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the stage ended before it could be interrupted:\n" + proc.stderr.read()
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    return err


def _state_dict(path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]


def _assert_same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, msg=k)


def _checkpoint_step(path) -> int:
    try:
        return torch.load(path, map_location="cpu", weights_only=False)["step"]
    except Exception:  # noqa: BLE001 - not written yet, or being replaced right now
        return 0


@pytest.mark.sim
def test_train_planner_interrupted_then_resumed_matches_an_uninterrupted_run(tiny_pipeline, tmp_path):
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.train.planner import TrainPlannerConfig, train_planner

    p = tiny_pipeline
    out = tmp_path / "planner"
    argv = ["train-planner", "--data", str(p["demos"]), "--out", str(out), "--steps", "400", "--batch-size", "8",
            "--val-fraction", "0", "--threads", "1", "--precision", "fp32", "--checkpoint-every", "20",
            "--no-progress", *TINY_PLANNER]
    err = _interrupt(argv, lambda: _checkpoint_step(out / "checkpoint.pt") >= 20)
    line = err.strip().splitlines()[-1]
    assert "Traceback" not in err and line.startswith("hinflow: train-planner interrupted at update ")
    assert "checkpoint.pt holds update" in line and "--resume" in line
    saved = torch.load(out / "checkpoint.pt", weights_only=False)["step"]
    assert 20 <= saved < 400 and not (out / "planner.pt").exists()

    cfg = TrainPlannerConfig(data=(p["demos"],), out=out, steps=400, batch_size=8, val_fraction=0.0, threads=1,
                             precision="fp32", checkpoint_every=20, progress=False,
                             model=PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2))
    with pytest.raises(HinflowError, match="another --out"):  # without --resume the folder is not reused
        train_planner(cfg)
    with pytest.raises(HinflowError, match="other settings: lr"):
        train_planner(replace(cfg, resume=True, lr=1e-3))
    res = train_planner(replace(cfg, resume=True))
    assert res["resumed_at"] == saved and not (out / "checkpoint.pt").exists()
    train_planner(replace(cfg, out=tmp_path / "straight"))
    _assert_same(_state_dict(out / "planner.pt"), _state_dict(tmp_path / "straight" / "planner.pt"))
    # the redone updates are logged once: the metrics match the uninterrupted run's, row for row (bar timing)
    rows = [(r.split(",")[0], r.split(",")[1]) for r in (out / "metrics.csv").read_text().splitlines()]
    straight = [(r.split(",")[0], r.split(",")[1]) for r in (tmp_path / "straight" / "metrics.csv").read_text().splitlines()]
    assert rows == straight
    with pytest.raises(HinflowError, match="nothing to resume"):
        train_planner(replace(cfg, resume=True))


@pytest.mark.sim
def test_pretrain_interrupted_then_resumed_matches_an_uninterrupted_run(tiny_pipeline, tmp_path):
    from hinflow.train.pretrain import PretrainConfig, pretrain
    from hinflow.policy.configuration import PolicyConfig

    p = tiny_pipeline
    out = tmp_path / "pretrain"
    argv = ["pretrain", "--demos", str(p["demos"]), "--planner", str(p["planner"]), "--out", str(out), "--steps",
            "300", "--batch-size", "8", "--threads", "1", "--precision", "fp32", "--checkpoint-every", "20",
            "--no-progress", *TINY_POLICY]
    err = _interrupt(argv, lambda: _checkpoint_step(out / "checkpoint.pt") >= 20)
    line = err.strip().splitlines()[-1]
    assert "Traceback" not in err and line.startswith("hinflow: pretrain interrupted at update ")
    assert "--resume" in line
    saved = torch.load(out / "checkpoint.pt", weights_only=False)["step"]
    assert 20 <= saved < 300

    cfg = PretrainConfig(demos=p["demos"], planner=p["planner"], out=out, steps=300, batch_size=8, threads=1,
                         precision="fp32", checkpoint_every=20, progress=False,
                         policy=PolicyConfig(image_size=32, dim=32, spatial_depth=1, temporal_depth=1, heads=2,
                                             head_hidden=64, conv_channels=8))
    with pytest.raises(HinflowError, match="started in fp32"):
        pretrain(replace(cfg, resume=True, precision="bf16"))
    res = pretrain(replace(cfg, resume=True, threads=1, checkpoint_every=7))  # how often it saves may change
    assert res["resumed_at"] == saved
    pretrain(replace(cfg, out=tmp_path / "straight"))
    _assert_same(_state_dict(out / "policy.pt"), _state_dict(tmp_path / "straight" / "policy.pt"))


@pytest.mark.sim
def test_online_interrupted_then_resumed_matches_an_uninterrupted_run(tiny_pipeline, tmp_path):
    """Also what makes an episode depend only on its seed: the resumed run's episodes run in a fresh env."""
    from hinflow.train.online import OnlineConfig, online

    p = tiny_pipeline
    out = tmp_path / "online"
    argv = ["online", "--policy", str(p["policy"]), "--planner", str(p["planner"]), "--demos", str(p["demos"]),
            "--out", str(out), "--env-steps", "200", "--episode-steps", "20", "--utd", "0.5", "--batch-size", "4",
            "--eval-every", "100000", "--eval-episodes", "1", "--threads", "1", "--precision", "fp32",
            "--checkpoint-every", "2", "--no-progress"]
    done = lambda: (out / "buffer").is_dir() and len(list((out / "buffer").glob("*.h5"))) >= 3  # noqa: E731
    err = _interrupt(argv, lambda: done() and (out / "checkpoint.pt").exists())
    line = err.strip().splitlines()[-1]
    assert "Traceback" not in err and line.startswith("hinflow: online interrupted at env step ")
    assert "checkpoint.pt holds env step" in line and "--resume" in line

    cfg = OnlineConfig(policy=p["policy"], planner=p["planner"], demos=p["demos"], out=out, env_steps=200,
                       episode_steps=20, utd=0.5, batch_size=4, eval_every=100_000, eval_episodes=1, threads=1,
                       precision="fp32", checkpoint_every=2, progress=False)
    online(replace(cfg, resume=True))
    online(replace(cfg, out=tmp_path / "straight"))
    a = torch.load(out / "checkpoint.pt", weights_only=False)
    b = torch.load(tmp_path / "straight" / "checkpoint.pt", weights_only=False)
    assert a["state"]["updates"] == b["state"]["updates"] == 100
    _assert_same(a["policy"], b["policy"])
    assert [h["success_rate"] for h in a["state"]["history"]] == [h["success_rate"] for h in b["state"]["history"]]


def test_a_root_moved_as_a_whole_resumes_but_other_data_is_refused(tmp_path):
    """Paths are compared as seen from the stage's folder: data, models and stage folders moved together keep
    them; a stage pointed at another data folder does not."""
    from hinflow.train.pretrain import RESUME_MAY_DIFFER, PretrainConfig
    from hinflow.resume import check_resume_config
    from hinflow.runlog import write_config

    old = PretrainConfig(demos=tmp_path / "a" / "data" / "demos", out=tmp_path / "a" / "runs" / "pre")
    write_config(old.out, old)
    moved = tmp_path / "b"
    (tmp_path / "a").rename(moved)
    check_resume_config(moved / "runs" / "pre", replace(old, demos=moved / "data" / "demos", out=moved / "runs" / "pre"),
                        RESUME_MAY_DIFFER, ("demos", "planner"))
    with pytest.raises(HinflowError, match="other settings: demos"):
        check_resume_config(moved / "runs" / "pre", replace(old, demos=moved / "data" / "other", out=moved / "runs" / "pre"),
                            RESUME_MAY_DIFFER, ("demos", "planner"))
