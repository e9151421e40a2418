"""No stage writes into a folder that already holds files; `hinflow run` clears only what it owns and left unfinished."""
import subprocess
import sys

import pytest

from hinflow.errors import HinflowError
from hinflow.runlog import check_new_out


def _snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_check_new_out_accepts_new_and_empty_folders_and_refuses_others(tmp_path):
    assert check_new_out(tmp_path / "a" / "b", "x") == tmp_path / "a" / "b"
    (tmp_path / "empty").mkdir()
    check_new_out(tmp_path / "empty", "x")
    held = tmp_path / "held"
    held.mkdir()
    (held / "policy.pt").write_bytes(b"weights")
    with pytest.raises(HinflowError, match=r"held already exists and holds policy\.pt: choose another --out for this pretraining"):
        check_new_out(held, "pretraining")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(HinflowError, match="afile already exists"):
        check_new_out(tmp_path / "afile", "x")
    with pytest.raises(HinflowError, match=r"cannot write .*afile/sub: .*afile is not writable"):
        check_new_out(tmp_path / "afile" / "sub", "x")


@pytest.mark.sim
def test_pretrain_planner_and_eval_refuse_an_existing_out_and_leave_it_as_it_was(tiny_pipeline, tmp_path):
    from hinflow.train.pretrain import PretrainConfig, pretrain
    from hinflow.eval.rollouts import evaluate
    from hinflow.train.planner import TrainPlannerConfig, train_planner

    p = tiny_pipeline
    for folder in (p["policy"].parent, p["planner"].parent):
        before = _snapshot(folder)
        with pytest.raises(HinflowError, match="already exists and holds"):
            if folder == p["policy"].parent:
                pretrain(PretrainConfig(demos=p["demos"], out=folder, steps=1, progress=False))
            else:
                train_planner(TrainPlannerConfig(data=(p["demos"],), out=folder, steps=1, progress=False))
        assert _snapshot(folder) == before
    ev = tmp_path / "eval"
    evaluate(p["policy"], p["planner"], 1, 0, ev, videos=0, progress=False)
    before = _snapshot(ev)
    with pytest.raises(HinflowError, match="holds episodes.csv: choose another --out for this evaluation"):
        evaluate(p["policy"], p["planner"], 1, 0, ev, videos=0, progress=False)
    assert _snapshot(ev) == before


@pytest.mark.sim
def test_online_vpt_on_a_hinflow_folder_names_what_is_there(tiny_pipeline, tmp_path):
    out = tmp_path / "online"
    out.mkdir()
    (out / "checkpoint.pt").write_bytes(b"a HinFlow online run")
    r = subprocess.run([sys.executable, "-m", "hinflow.cli", "online-vpt", "--demos", str(tiny_pipeline["demos"]),
                        "--videos", str(tiny_pipeline["demos"]), "--out", str(out)], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "already exists and holds checkpoint.pt: choose another --out for this Online VPT run" in r.stderr
    assert (out / "checkpoint.pt").read_bytes() == b"a HinFlow online run"
