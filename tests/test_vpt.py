"""Online VPT: the IDM sees (t, t+1) pairs, pseudo-labels fill every video step, rollouts carry no success,
and a tiny run goes through every stage."""
import json

import numpy as np
import pytest

from hinflow.train.online_vpt import OnlineVPTConfig, TransitionDataset, _as_transitions, idm_config, online_vpt, pseudo_label
from hinflow.data.datasets import load_episodes
from hinflow.data.hdf5 import EpisodeData, ViewData, read_episode
from hinflow.policy.configuration import PolicyConfig
from hinflow.policy.modeling import FlowPolicy

TINY = PolicyConfig(image_size=32, dim=32, spatial_depth=1, temporal_depth=1, heads=2, head_hidden=64, conv_channels=8)


def episode(T=5, actions=True):
    video = np.stack([np.full((32, 32, 3), 10 * t, np.uint8) for t in range(T)])  # frame t has value 10 t
    views = {v: ViewData(video=video, points=np.zeros((T, 1, 2)), tracks=np.zeros((T, 17, 1, 2)),
                         vis=np.ones((T, 17, 1), bool)) for v in ("third", "wrist")}
    return EpisodeData(task="maniskill/place-sphere", kind="demos", seed=0, proprio=np.arange(T * 8, dtype=np.float32).reshape(T, 8),
                       success=np.zeros(T, bool), views=views,
                       actions=np.arange(T * 4, dtype=np.float32).reshape(T, 4) / 100 if actions else None)


def test_transitions_pair_each_frame_with_the_next():
    ds = TransitionDataset([episode()])
    assert len(ds) == 5
    item = ds[2]
    assert item["images"].shape == (2, 2, 3, 32, 32)
    assert item["images"][0, :, 0, 0, 0].tolist() == [20, 30]
    assert item["proprio"][:, 0].tolist() == [16, 24]
    assert np.allclose(item["actions"].numpy(), [[0.08, 0.09, 0.10, 0.11]])
    assert ds[4]["images"][1, :, 0, 0, 0].tolist() == [40, 40]  # the last frame pairs with itself


def test_pseudo_labels_cover_every_step_and_leave_the_video_alone():
    cfg = idm_config(TINY)
    idm = FlowPolicy(cfg)
    vid = episode(T=7, actions=False)
    (lab,) = pseudo_label(idm, [vid])
    assert vid.actions is None and lab.actions.shape == (7, 4)
    assert np.abs(lab.actions).max() <= 1 and lab.views["third"].video is vid.views["third"].video


def test_rollouts_given_to_the_idm_carry_no_success(expert_episode):
    (ep,) = _as_transitions(expert_episode, 32)
    assert expert_episode.succeeded and not ep.success.any()
    assert np.array_equal(ep.actions, np.stack(expert_episode.actions))
    assert ep.views["wrist"].video.shape == (len(expert_episode), 32, 32, 3)


@pytest.mark.sim
def test_tiny_online_vpt_run(tiny_pipeline, tmp_path):
    out = tmp_path / "vpt"
    cfg = OnlineVPTConfig(demos=tiny_pipeline["demos"], videos=tiny_pipeline["demos"], out=out, env_steps=12,
                          iteration_steps=6, idm_steps=3, idm_finetune_steps=2, policy_steps=3, policy_finetune_steps=2,
                          batch_size=4, episode_steps=6, eval_episodes=1, threads=1, policy=TINY, progress=False)
    s = online_vpt(cfg)
    assert s["env_steps"] == 12 and s["episodes"] == 2
    assert [h["env_steps"] for h in s["history"]] == [0, 6, 12]
    assert len(s["idm_loss"]) == 3 and len(s["policy_loss"]) == 3
    assert (out / "policy.pt").exists() and (out / "success_curve.png").exists()
    assert json.loads((out / "summary.json").read_text())["videos"] == 2
    from hinflow.policy.checkpoint import load_policy

    policy, ck = load_policy(out / "policy.pt")
    assert ck["method"] == "online-vpt" and not policy.cfg.use_flows
    # `hinflow diagnose rollout-stats` reads its rollouts as it reads HinFlow's buffer; they track no target points
    from hinflow.diagnose.rollout_stats import RolloutStatsConfig, rollout_stats

    stats = rollout_stats(RolloutStatsConfig(runs=(out,)))["runs"][str(out)]
    eps = [read_episode(f) for f in sorted((out / "rollouts").glob("rollout_*.h5"))]
    assert stats["episodes"] == len(eps) == 2 and stats["episodes_target_moved_5px"] is None
    assert stats["closed_gripper_share"] == pytest.approx(np.mean([(e.actions[:, -1] < 0).mean() for e in eps]))
    # `hinflow diagnose idm-error` scores its IDM on the demos' every step, with the labels the videos would get
    from hinflow.diagnose.idm_error import IdmErrorConfig, idm_error, load_idm

    (err,) = idm_error(IdmErrorConfig(idms=(out,), demos=(tiny_pipeline["demos"],)))["idms"].values()
    err = err[str(tiny_pipeline["demos"])]
    demos = [read_episode(f) for f in sorted(tiny_pipeline["demos"].glob("episode_*.h5"))]
    assert err["transitions"] == sum(d.num_steps for d in demos) and err["seeds"] == sorted(d.seed for d in demos)
    labels = np.concatenate([e.actions for e in pseudo_label(load_idm(out), load_episodes(tiny_pipeline["demos"], 32))])
    truth = np.concatenate([d.actions for d in demos])
    assert err["mse"] == pytest.approx(float(((labels - truth) ** 2).mean()), rel=1e-5)


@pytest.mark.sim
def test_no_success_signal_reaches_online_vpt(tiny_pipeline, tmp_path, monkeypatch):
    """Flip every success flag the simulator reports: Online VPT's policy and IDM must come out bit-identical (the
    online phase runs its episodes to the horizon and keeps no success), while its evaluations see the flip."""
    import torch

    from conftest import force_success
    from hinflow.methods import METHODS
    from hinflow.runlog import load_checkpoint
    from hinflow.train.online_vpt import START_POLICY

    # every online method has its own such test: HinFlow's is tests/test_online.py's
    assert {m.pipeline for m in METHODS.values()} - {"offline"} == {"hinflow", "online-vpt"}
    weights, hist = {}, {}
    for forced in (False, True):
        force_success(monkeypatch, forced)
        out = tmp_path / f"forced_{forced}"
        cfg = OnlineVPTConfig(demos=tiny_pipeline["demos"], videos=tiny_pipeline["demos"], out=out, env_steps=12,
                              iteration_steps=6, idm_steps=3, idm_finetune_steps=2, policy_steps=3,
                              policy_finetune_steps=2, batch_size=4, episode_steps=6, eval_episodes=1, threads=1,
                              policy=TINY, progress=False)
        s = online_vpt(cfg)
        assert s["episodes"] == 2  # two 6-step episodes: none cut short by a success
        weights[forced] = {name: load_checkpoint(out / name, kind)["state_dict"]
                           for name, kind in (("policy.pt", "policy"), ("idm.pt", "idm"), (START_POLICY, "policy"))}
        hist[forced] = [h["success_rate"] for h in s["history"]]
    for name in weights[False]:
        for k, v in weights[False][name].items():
            torch.testing.assert_close(v, weights[True][name][k], rtol=0, atol=0)
    assert set(hist[False]) == {0.0} and set(hist[True]) == {1.0}


@pytest.mark.sim
def test_online_vpt_stopped_and_resumed_ends_as_an_uninterrupted_run(tiny_pipeline, tmp_path, monkeypatch):
    """Stopped in its second iteration, after a rollout the checkpoint does not list: `resume` drops that rollout,
    redoes it from the same seed and ends with the uninterrupted run's weights, history and log rows."""
    import torch

    from hinflow.errors import HinflowError
    from hinflow.runlog import load_checkpoint
    from hinflow.train import online_vpt as vpt

    def config(out, **kw):
        return OnlineVPTConfig(demos=tiny_pipeline["demos"], videos=tiny_pipeline["demos"], out=out, env_steps=24,
                               iteration_steps=12, idm_steps=3, idm_finetune_steps=2, policy_steps=3,
                               policy_finetune_steps=2, batch_size=4, episode_steps=6, eval_episodes=1, threads=1,
                               policy=TINY, progress=False, **kw)

    whole = online_vpt(config(tmp_path / "whole"))
    real, calls = vpt.run_episode, []

    def stop_at_the_fourth(*args, **kwargs):  # episodes 0-1 make the first iteration; 2 is written, 3 is cut
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    cut = tmp_path / "cut"
    monkeypatch.setattr(vpt, "run_episode", stop_at_the_fourth)
    with pytest.raises(KeyboardInterrupt, match="online-vpt interrupted at env step 18 of 24; .*checkpoint.pt holds "
                                                "env step 12: run the same command with --resume"):
        online_vpt(config(cut))
    monkeypatch.setattr(vpt, "run_episode", real)
    assert sorted(p.name for p in (cut / vpt.ROLLOUTS).iterdir()) == [f"rollout_00000{i}.h5" for i in range(3)]
    assert load_checkpoint(cut / "checkpoint.pt", "online-vpt")["state"]["env_steps"] == 12
    with pytest.raises(HinflowError, match="pass --resume to continue it"):  # a stopped run is not overwritten
        online_vpt(config(cut))
    with pytest.raises(HinflowError, match="other settings"):  # nor continued with other learning settings
        online_vpt(config(cut, resume=True, finetune_lr=1e-3))
    resumed = online_vpt(config(cut, resume=True))

    for key in ("history", "idm_loss", "policy_loss", "env_steps", "episodes"):
        assert resumed[key] == whole[key], key
    for name, kind in (("policy.pt", "policy"), ("idm.pt", "idm"), (vpt.START_POLICY, "policy")):
        a, b = load_checkpoint(tmp_path / "whole" / name, kind), load_checkpoint(cut / name, kind)
        for k, v in a["state_dict"].items():
            torch.testing.assert_close(v, b["state_dict"][k], rtol=0, atol=0)
    rows = lambda run: (run / "metrics.csv").read_text().splitlines()  # noqa: E731
    assert rows(cut) == rows(tmp_path / "whole")  # the redone steps are logged once
