"""Every stage records the config that made it; `hinflow run` reuses a stage only when it matches, and its
summary reports what was used."""
import json
import shutil

import pytest

from hinflow.errors import HinflowError

pytestmark = pytest.mark.sim


def _root(tiny_pipeline, tmp_path):
    root = tmp_path / "root"
    for kind in ("videos", "demos"):
        shutil.copytree(tiny_pipeline["demos"], root / "data" / "place-sphere" / kind)
    (root / "planner" / "place-sphere").mkdir(parents=True)
    shutil.copy(tiny_pipeline["planner"], root / "planner" / "place-sphere" / "planner.pt")
    return root


def _cfg(root, **kw):
    from hinflow.pipeline.run import RunConfig

    return RunConfig(method="bc", preset="tiny", root=root, threads=1, eval_workers=0, collect_workers=1, **kw)


def test_run_reuses_only_matching_stages_and_reports_what_it_used(tiny_pipeline, tmp_path):
    from hinflow.pipeline.run import run

    root = _root(tiny_pipeline, tmp_path)
    pre = root / "runs" / "place-sphere" / "bc_seed0" / "pretrain"
    pre.mkdir(parents=True)  # a pretraining killed before its policy.pt: the retry starts this folder afresh
    (pre / "metrics.csv").write_text("step,tag,value\n999999,losses/action_mse,123.0\n")
    s = run(_cfg(root))
    assert "999999" not in (pre / "metrics.csv").read_text()
    assert s["used"] == {"videos": 2, "demos": 2, "planner_steps": None, "pretrain_steps": 5, "online_steps": None}
    assert json.loads((pre / "config.json").read_text())["steps"] == 5
    before = (pre / "policy.pt").read_bytes()
    with pytest.raises(HinflowError, match=r"pretrain was made with steps 5 \(this run: 7\): give another --root, or --retrain pretrain"):
        run(_cfg(root, pretrain_steps=7))
    assert (pre / "policy.pt").read_bytes() == before
    s = run(_cfg(root, pretrain_steps=7, retrain=("pretrain",)))
    assert s["used"]["pretrain_steps"] == 7 and s["budget"]["pretrain_steps"] == 7
    assert len((pre.parent / "eval" / "episodes.csv").read_text().splitlines()) == 2  # re-evaluated afresh
    with pytest.raises(HinflowError, match=r"holds 2 demos, this run asks for 1: give --demos 2, or another --root"):
        run(_cfg(root, demos=1, pretrain_steps=7))


def test_a_planner_made_with_another_budget_is_not_reused(tiny_pipeline, tmp_path):
    from hinflow.pipeline.run import RunConfig, prepare_task

    root = _root(tiny_pipeline, tmp_path)
    (root / "planner" / "place-sphere" / "config.json").write_text(json.dumps({"steps": 999}))
    with pytest.raises(HinflowError, match=r"planner/place-sphere was made with steps 999 \(this run: 5\).*--retrain planner"):
        prepare_task(RunConfig(method="hinflow", preset="tiny", root=root, threads=1, collect_workers=1))


def test_online_resume_refuses_other_settings(tiny_pipeline, tmp_path):
    from dataclasses import replace

    from hinflow.train.online import online
    from test_online import _online_cfg

    out = tmp_path / "online"
    cfg = replace(_online_cfg(tiny_pipeline, out), env_steps=20)
    online(cfg)
    assert json.loads((out / "config.json").read_text())["lr"] == cfg.lr
    with pytest.raises(HinflowError, match=r"was started with other settings: lr 0\.0002 \(now 0\.001\)"):
        online(replace(cfg, resume=True, env_steps=40, lr=1e-3))
    online(replace(cfg, resume=True, env_steps=40, eval_every=20_000))  # a longer run may evaluate less often
    assert json.loads((out / "config.json").read_text())["env_steps"] == 40
    history = json.loads((out / "summary.json").read_text())["history"]
    s = online(replace(cfg, resume=True, env_steps=40, eval_every=20_000))  # resuming a finished run changes nothing
    assert s["history"] == history and [h["env_steps"] for h in history] == [0, 20, 40]


def test_collect_resume_refuses_another_resolution(tmp_path):
    from hinflow.data.collect import collect

    out = tmp_path / "demos"
    collect("maniskill/place-sphere", 1, "demos", out, image_size=64, progress=False)
    with pytest.raises(HinflowError, match=r"holds 64 px episodes \(episode_00000\.h5\); resume it with --image-size 64"):
        collect("maniskill/place-sphere", 2, "demos", out, resume=True, image_size=96, progress=False)


def test_run_resumes_an_interrupted_pretraining_to_the_weights_of_an_uninterrupted_one(tiny_pipeline, tmp_path,
                                                                                        monkeypatch):
    import torch

    import hinflow.train.pretrain
    from hinflow.pipeline.run import run
    from hinflow.resume import Interrupted

    calls = {"n": 0}
    real = hinflow.train.pretrain.stop_if_interrupted

    def ctrl_c_at_update_8():
        calls["n"] += 1
        if calls["n"] == 8:
            raise KeyboardInterrupt
        real()

    cfg = _cfg(_root(tiny_pipeline, tmp_path), pretrain_steps=12)
    pre = cfg.root / "runs" / "place-sphere" / "bc_seed0" / "pretrain"
    monkeypatch.setattr(hinflow.train.pretrain, "stop_if_interrupted", ctrl_c_at_update_8)  # Ctrl-C during update 8
    with pytest.raises(Interrupted, match="update 8 of 12"):
        run(cfg)
    monkeypatch.setattr(hinflow.train.pretrain, "stop_if_interrupted", real)
    assert torch.load(pre / "checkpoint.pt", weights_only=False)["step"] == 5  # the tiny preset saves every 5
    run(cfg)  # the same run again: it continues the stage from update 5
    resumed = torch.load(pre / "policy.pt", weights_only=False)["state_dict"]
    straight = _cfg(_root(tiny_pipeline, tmp_path / "b"), pretrain_steps=12)
    run(straight)
    for k, v in torch.load(straight.root / "runs" / "place-sphere" / "bc_seed0" / "pretrain" / "policy.pt",
                           weights_only=False)["state_dict"].items():
        torch.testing.assert_close(resumed[k], v, rtol=0, atol=0)


def test_stages_log_their_resolved_config_to_tensorboard(tiny_pipeline):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    for stage, key in (("planner", "data"), ("policy", "demos")):
        acc = EventAccumulator(str(tiny_pipeline["root"] / stage / "tb"))
        acc.Reload()
        assert "config/text_summary" in acc.Tags()["tensors"], stage
        text = acc.Tensors("config/text_summary")[0].tensor_proto.string_val[0].decode()
        assert f'"{key}"' in text and '"steps": 5' in text
