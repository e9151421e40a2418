"""Evaluation spread over worker processes gives the same per-seed episodes as in one process."""
import csv

import pytest

pytestmark = pytest.mark.sim


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_parallel_evaluation_matches_sequential(tiny_pipeline, tmp_path):
    import torch

    from hinflow.eval.rollouts import evaluate

    torch.set_num_threads(1)  # as in the workers, so both sides round alike
    p = tiny_pipeline
    seq = evaluate(p["policy"], p["planner"], 3, 7, tmp_path / "seq", videos=1, progress=False, max_steps=40)
    par = evaluate(p["policy"], p["planner"], 3, 7, tmp_path / "par", videos=1, progress=False, workers=2, max_steps=40)
    assert seq == par
    rows = _rows(tmp_path / "par" / "episodes.csv")
    assert [r["seed"] for r in rows] == ["7", "8", "9"]  # in seed order, whichever worker finished first
    assert all(int(r["steps"]) <= 40 for r in rows)
    assert rows == _rows(tmp_path / "seq" / "episodes.csv")
    assert (tmp_path / "par" / "rollout_seed7.mp4").exists() and not (tmp_path / "par" / "rollout_seed8.mp4").exists()


def test_parallel_evaluation_of_a_missing_checkpoint_is_one_clear_error(tmp_path):
    from hinflow.errors import HinflowError
    from hinflow.eval.rollouts import evaluate

    with pytest.raises(HinflowError, match="nope.pt"):
        evaluate(tmp_path / "nope.pt", None, 2, 0, tmp_path / "ev", workers=2, progress=False)
