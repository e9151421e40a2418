"""Numbers out of range stop at parsing with one line naming the option, before any work or folder is made."""
import pytest

from hinflow import cli

CASES = [
    ("collect --episodes 0 --out {out}", "--episodes must be at least 1, not 0"),
    ("collect --point-sets 0 --out {out}", "--point-sets must be at least 1, not 0"),
    ("train-planner --steps -1 --out {out}", "--steps must be at least 1, not -1"),
    ("train-planner --batch-size 0 --out {out}", "--batch-size must be at least 1, not 0"),
    ("train-planner --frames 0 --out {out}", "--frames must be at least 1, not 0"),
    ("train-planner --val-fraction 1.0 --out {out}", "--val-fraction must be in [0, 1), not 1.0"),
    ("pretrain --batch-size 0 --out {out}", "--batch-size must be at least 1, not 0"),
    ("pretrain --lr 0 --out {out}", "--lr must be above 0, not 0.0"),
    ("eval --policy p.pt --episodes 0 --out {out}", "--episodes must be at least 1, not 0"),
    ("online --policy p.pt --planner q.pt --batch-size 0 --out {out}", "--batch-size must be at least 1, not 0"),
    ("online --policy p.pt --planner q.pt --checkpoint-every 0 --out {out}", "--checkpoint-every must be at least 1, not 0"),
    ("online --policy p.pt --planner q.pt --env-steps -1 --out {out}", "--env-steps must be at least 1, not -1"),
    ("online --policy p.pt --planner q.pt --ema-decay 1.0 --out {out}", "--ema-decay must be in [0, 1), not 1.0"),
    ("online --policy p.pt --planner q.pt --gripper-flip-prob 2 --out {out}", "--gripper-flip-prob must be in [0, 1], not 2.0"),
    ("online-vpt --eval-episodes 0 --out {out}", "--eval-episodes must be at least 1, not 0"),
    ("show-flows --every 0 --out {out}/x.mp4", "--every must be at least 1, not 0"),
    ("run --utd 0 --root {out}", "--utd must be above 0, not 0.0"),
    ("run --online-steps 0 --root {out}", "--online-steps must be at least 1, not 0"),
    ("sweep --workers 0 --root {out}", "--workers must be at least 1, not 0"),
]


@pytest.mark.parametrize("argv, message", CASES, ids=[c[0].split(" --out")[0].split(" --root")[0] for c in CASES])
def test_out_of_range_option_is_one_line_and_makes_nothing(argv, message, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    monkeypatch.setattr("sys.argv", ["hinflow", *argv.format(out=out).split()])
    with pytest.raises(SystemExit) as e:
        cli.main()
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err == f"hinflow: error: {message}"
    assert not out.exists()


def test_planner_horizon_other_than_the_datas_is_refused_before_loading(tmp_path):
    from hinflow.data.hdf5 import write_episode
    from hinflow.errors import HinflowError
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.train.planner import TrainPlannerConfig, train_planner
    from test_data_format import _episode

    (tmp_path / "videos").mkdir()
    write_episode(tmp_path / "videos" / "episode_00000.h5", _episode(kind="videos"))
    with pytest.raises(HinflowError, match=r"--horizon 8: the planner predicts the 16 future steps .* give --horizon 16"):
        train_planner(TrainPlannerConfig(data=(tmp_path / "videos",), out=tmp_path / "p", steps=1, progress=False,
                                         model=PlannerConfig(image_size=32, patch_size=16, horizon=8, track_patch=4)))
    assert not (tmp_path / "p").exists()


def test_ctrl_c_is_one_line_and_exit_130(tmp_path):
    """Interrupted mid-collection (once its progress bar shows): exit 130, the last line says what to do."""
    import signal
    import subprocess
    import sys
    import time

    err_path = tmp_path / "stderr.txt"
    with open(err_path, "w") as err_file:
        proc = subprocess.Popen([sys.executable, "-m", "hinflow.cli", "collect", "--kind", "demos", "--episodes", "50",
                                 "--image-size", "64", "--out", str(tmp_path / "demos")],
                                stdout=subprocess.DEVNULL, stderr=err_file)
        deadline = time.time() + 240
        while "collect demos" not in err_path.read_text() and time.time() < deadline:
            time.sleep(0.2)
        time.sleep(1.0)  # inside an episode
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=120)
    err = err_path.read_text()
    assert proc.returncode == 130, err[-2000:]
    lines = [ln for ln in err.replace("\r", "\n").splitlines() if ln.strip()]
    assert "Traceback" not in err and lines[-1].startswith("hinflow: interrupted;"), err[-2000:]


@pytest.mark.parametrize("argv, message", [
    ("collect --episodes abc", "hinflow: error: Error parsing --episodes: invalid literal for int() with base 10: 'abc' (see hinflow collect --help)"),
    ("collect --nope 1", "hinflow: error: Unrecognized options: --nope, 1 (see hinflow collect --help)"),
    ("eval", "hinflow: error: Missing from hinflow eval: --policy PATH a policy checkpoint (pretrain's or online's policy.pt) (required) (see hinflow eval --help)"),
    ("run --preset huge", "hinflow: error: invalid choice 'huge' for argument '--preset'. Expected one of ('default', 'cpu', "
                          "'paper', 'demo', 'tiny'). (see hinflow run --help)"),
])
def test_parse_errors_are_one_line(argv, message, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["hinflow", *argv.split()])
    with pytest.raises(SystemExit) as e:
        cli.main()
    assert e.value.code == 2
    assert capsys.readouterr().err.strip() == message


def test_help_still_prints_and_exits_0(monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["hinflow", "collect", "--help"])
    with pytest.raises(SystemExit) as e:
        cli.main()
    assert e.value.code == 0 and "--episodes" in capsys.readouterr().out


def test_the_committed_bad_input_table_is_current_and_every_case_passes():
    """scripts/bad_inputs.py ran every case it lists (>= 60), all passed, and docs/reliability.md shows that run."""
    import json
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    sys.path.insert(0, str(root / "scripts"))
    try:
        import bad_inputs
    finally:
        sys.path.pop(0)
    result = json.loads((root / "benchmarks" / "results" / "bad_inputs.json").read_text())
    assert [r["argv"] for r in result["rows"]] == [argv for _, _, argv in bad_inputs.CASES]
    assert result["cases"] == len(bad_inputs.CASES) >= 60 and result["passed"] == result["cases"]
    doc = (root / "docs" / "reliability.md").read_text()
    assert f"{result['passed']} of {result['cases']} cases pass" in doc
    assert all(r["stderr"].startswith("hinflow: error: ") for r in result["rows"])
