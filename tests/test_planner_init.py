"""train-planner --init: a planner fine-tuned from another starts from its weights; another network, or a file that
is no planner, is refused in one line and nothing is written."""
from dataclasses import replace

import pytest
import torch

from hinflow.errors import HinflowError
from hinflow.planner.checkpoint import load_planner
from hinflow.planner.folder import sha256
from hinflow.planner.track_transformer import PlannerConfig
from hinflow.runlog import load_checkpoint
from hinflow.train.planner import TrainPlannerConfig, train_planner

TINY = PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2)  # tiny_pipeline's planner


def _weights(path):
    return {k: v.clone() for k, v in load_planner(path).state_dict().items()}


def _train(data, out, **kw):
    cfg = TrainPlannerConfig(data=(data,), out=out, steps=1, batch_size=4, val_fraction=0.0, lr=1e-12, warmup=1,
                             weight_decay=0.0, threads=1, progress=False, **kw)
    return train_planner(cfg)


def test_a_planner_fine_tuned_from_another_starts_from_its_weights(tiny_pipeline, tmp_path):
    """... with other training-only settings too (here no image masking and dropout: the same network)."""
    source = _weights(tiny_pipeline["planner"])
    res = _train(tiny_pipeline["demos"], tmp_path / "tuned", model=replace(TINY, mask_ratio=0.0, dropout=0.2),
                 init=tiny_pipeline["planner"], seed=7)
    steps = load_checkpoint(tiny_pipeline["planner"], "planner")["step"]
    assert res["init"] == {"path": str(tiny_pipeline["planner"]), "sha256": sha256(tiny_pipeline["planner"]),
                           "steps": steps, "card": None}  # what it started from, kept in planner_eval.json
    _train(tiny_pipeline["demos"], tmp_path / "fresh", model=TINY, seed=7)
    tuned, fresh = _weights(tmp_path / "tuned" / "planner.pt"), _weights(tmp_path / "fresh" / "planner.pt")
    assert all(torch.allclose(tuned[k], source[k], atol=1e-6) for k in source)  # one update at lr 1e-12 moves nothing
    assert not all(torch.allclose(fresh[k], source[k], atol=1e-3) for k in source)  # the seed's own weights


def test_init_from_a_different_network_or_no_planner_is_refused_in_one_line(tiny_pipeline, tmp_path):
    wider = PlannerConfig(image_size=32, patch_size=16, dim=64, depth=1, heads=2)
    with pytest.raises(HinflowError, match=r"its network differs from the one configured: --dim 64 \(its 32\)"):
        _train(tiny_pipeline["demos"], tmp_path / "wider", model=wider, init=tiny_pipeline["planner"])
    with pytest.raises(HinflowError, match="--init .*policy.pt"):
        _train(tiny_pipeline["demos"], tmp_path / "policy", model=TINY, init=tiny_pipeline["policy"])
    assert not (tmp_path / "wider").exists() and not (tmp_path / "policy").exists()
