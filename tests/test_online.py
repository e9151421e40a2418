"""The online phase: hindsight relabelling, the buffer, no success signal, and kill/resume."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from hinflow.data.replay import ReplayBuffer
from hinflow.errors import HinflowError
from test_data_format import _episode


def test_demos_are_never_evicted():
    buf = ReplayBuffer(capacity=20, frame_stack=2, flow_len=8, chunk=5)
    for s in range(2):
        buf.add_demo(_episode(T=7, seed=100 + s))
    for s in range(10):
        buf.add(_episode(kind="demos", T=7, seed=s))
    kept = buf.fingerprint()
    assert [k[2] for k in kept[:2]] == [100, 101]  # both demos, still first
    assert buf.online_steps <= 20 and [e.seed for e in buf.online] == [7, 8, 9][-len(buf.online):]
    batch = buf.sample(16)
    assert batch["actions"].shape == (16, 5, 4) and "success" not in batch


@pytest.mark.parametrize("fraction", [0.0, 0.25, 1.0])
def test_demo_fraction_fixes_the_demos_share_of_each_batch(fraction):
    buf = ReplayBuffer(capacity=1000, frame_stack=2, flow_len=8, chunk=5, seed=1, demo_fraction=fraction)
    demo = _episode(T=10, seed=100)
    demo.actions[:] = -1.0  # marks demo items; online actions are in [0, 1)
    buf.add_demo(demo)
    for s in range(9):  # 90 online steps against 10 demo steps
        buf.add(_episode(T=10, seed=s))
    from_demos = np.array([(buf.sample(32)["actions"][:, 0, 0] < 0).sum().item() for _ in range(200)])
    if fraction == 0:  # uniform over steps: binomial around 10 % of 32
        assert 2.0 < from_demos.mean() < 4.5 and from_demos.std() > 0.5
    else:
        assert (from_demos == round(fraction * 32)).all()
    with pytest.raises(ValueError, match="demo_fraction"):
        ReplayBuffer(capacity=10, frame_stack=2, flow_len=8, chunk=5, demo_fraction=1.5)


@pytest.mark.sim
@pytest.mark.parametrize("point_sets", [1, 3])
def test_relabelled_flows_equal_tracker_ground_truth(place_sphere_env, expert_episode, point_sets):
    from hinflow.train.online import relabel_in_hindsight
    from hinflow.tracking import Clip, GroundTruthTracker
    from hinflow.tracking.label import default_samplers

    env, ep = place_sphere_env, expert_episode
    samplers = default_samplers(env.spec_, env.body_names, env.image_size)
    data = relabel_in_hindsight(ep, env.spec_, env.body_names, samplers, GroundTruthTracker(), np.random.default_rng(4),
                                env.image_size, env.image_size, point_sets)
    assert not data.success.any() and not data.success_recorded and data.kind == "rollouts"
    n = samplers["third"].num_points
    third, wrist = data.views["third"], data.views["wrist"]
    assert third.point_sets == point_sets and third.points.shape[1] == point_sets * n
    assert wrist.point_sets == 1 and wrist.points.shape[1] == 32  # the fixed grid: one set is all there is
    if point_sets > 1:  # independent draws, not copies
        assert np.abs(third.points[:, third.point_set(0)] - third.points[:, third.point_set(1)]).mean() > 0.01
    np.testing.assert_array_equal(data.actions, np.stack(ep.actions))
    for view in ("third", "wrist"):
        clip = Clip.from_observations(ep.observations, view)
        vd = data.views[view]
        T = len(ep)
        q = vd.points * env.image_size
        tracks, vis = GroundTruthTracker().track(clip, np.arange(T), q, 16)
        np.testing.assert_allclose(vd.tracks * env.image_size, tracks, atol=1e-3)
        np.testing.assert_array_equal(vd.vis, vis)
        assert np.abs(tracks[:, 16] - tracks[:, 0]).max() > 5  # something really moved


@pytest.mark.sim
def test_relabelling_with_a_video_tracker_follows_ground_truth(place_sphere_env, expert_episode):
    """--tracker lk: the same rollout relabelled from its video alone lands near the simulator's tracks."""
    from hinflow.train.online import relabel_in_hindsight
    from hinflow.tracking import Clip, GroundTruthTracker, make_tracker
    from hinflow.tracking.label import default_samplers

    env, ep = place_sphere_env, expert_episode
    samplers = default_samplers(env.spec_, env.body_names, env.image_size)
    data = relabel_in_hindsight(ep, env.spec_, env.body_names, samplers, make_tracker("lk"), np.random.default_rng(4),
                                env.image_size, env.image_size)
    vd = data.views["third"]
    gt, gt_vis = GroundTruthTracker().track(Clip.from_observations(ep.observations, "third"), np.arange(len(ep)),
                                            vd.points * env.image_size, 16)
    err = np.linalg.norm(vd.tracks[:, 4] * env.image_size - gt[:, 4], axis=-1)[gt_vis[:, 4]]
    moved = np.linalg.norm(gt[:, 4] - gt[:, 0], axis=-1)[gt_vis[:, 4]]
    assert np.median(err) < 2.0
    assert np.mean(err) < 0.5 * np.mean(moved)  # far better than assuming the points stand still


def _online_cfg(p, out, **kw):
    from hinflow.train.online import OnlineConfig

    return OnlineConfig(policy=p["policy"], planner=p["planner"], demos=p["demos"], out=out, env_steps=40,
                        episode_steps=20, utd=0.5, batch_size=4, eval_every=10_000, eval_episodes=1, threads=1,
                        progress=False, **kw)


@pytest.mark.sim
def test_no_success_signal_reaches_the_learner(tiny_pipeline, tmp_path, monkeypatch):
    """Flip every success flag the simulator reports: the learned policy must come out bit-identical."""
    from hinflow.train.online import online
    from conftest import force_success

    params = {}
    for forced in (False, True):
        force_success(monkeypatch, forced)
        out = tmp_path / f"forced_{forced}"
        online(_online_cfg(tiny_pipeline, out))
        params[forced] = torch.load(out / "checkpoint.pt", weights_only=False)["policy"]
    for k in params[False]:
        torch.testing.assert_close(params[False][k], params[True][k], rtol=0, atol=0)
    # and the evaluation and the rollout chart did see the difference (the only readers of success)
    for forced in (False, True):
        rows = [r.split(",") for r in (tmp_path / f"forced_{forced}" / "metrics.csv").read_text().splitlines()]
        logged = [float(r[2]) for r in rows if r[1] == "charts/rollout_success"]
        assert len(logged) == 2 and set(logged) == {float(forced)}  # 40 steps = 2 episodes of 20
    hist_false = json.loads((tmp_path / "forced_False" / "summary.json").read_text())["history"]
    hist_true = json.loads((tmp_path / "forced_True" / "summary.json").read_text())["history"]
    assert hist_false[-1]["success_rate"] == 0.0 and hist_true[-1]["success_rate"] == 1.0


@pytest.mark.sim
def test_sigkill_then_resume_restores_checkpoint_state(tiny_pipeline, tmp_path):
    p = tiny_pipeline
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "hinflow.cli", "online", "--policy", str(p["policy"]), "--planner", str(p["planner"]),
           "--demos", str(p["demos"]), "--out", str(out), "--env-steps", "400", "--episode-steps", "20",
           "--utd", "0.5", "--batch-size", "4", "--eval-every", "100000", "--eval-episodes", "1", "--threads", "1",
           "--checkpoint-every", "2", "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    # kill right after an odd-numbered episode: its file exists but no checkpoint covers it
    while time.time() < deadline:
        files = sorted((out / "buffer").glob("*.h5")) if (out / "buffer").exists() else []
        if len(files) >= 3 and len(files) % 2 == 1 and (out / "checkpoint.pt").exists():
            break
        time.sleep(0.05)
    else:
        proc.kill()
        pytest.fail("the online run wrote no checkpoint and 3 episodes within 300 s (a machine this busy cannot "
                    "time the kill)")
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    at_ckpt = ck["state"]
    assert at_ckpt["env_steps"] == 20 * len(at_ckpt["buffer_files"])
    on_disk = sorted(f.name for f in (out / "buffer").glob("*.h5"))
    assert len(on_disk) > len(at_ckpt["buffer_files"]), "the kill should land between checkpoints"

    # resume to exactly the checkpoint's step count: nothing new runs, so the state must be the checkpoint's
    from hinflow.train.online import online

    cfg = _online_cfg(p, out, resume=True, checkpoint_every=2)
    cfg.env_steps = at_ckpt["env_steps"]
    summary = online(cfg)
    assert summary["env_steps"] == at_ckpt["env_steps"] and summary["episodes"] == at_ckpt["episodes"]
    assert sorted(f.name for f in (out / "buffer").glob("*.h5")) == sorted(at_ckpt["buffer_files"])
    after = torch.load(out / "checkpoint.pt", weights_only=False)
    assert after["state"]["buffer_files"] == at_ckpt["buffer_files"]
    assert after["state"]["updates"] == at_ckpt["updates"]
    for k, v in ck["policy"].items():
        torch.testing.assert_close(after["policy"][k], v, rtol=0, atol=0)
    # the run leaves its weights as an ordinary policy checkpoint for `hinflow eval`
    from hinflow.policy.checkpoint import load_policy

    exported, _ = load_policy(out / "policy.pt")
    for k, v in exported.state_dict().items():
        torch.testing.assert_close(v, after["policy"][k], rtol=0, atol=0)


@pytest.mark.sim
def test_weight_average_acts_is_exported_and_resumes(tiny_pipeline, tmp_path):
    """With --ema-decay the averaged weights are what the run saves as its policy, and resuming keeps them."""
    from hinflow.policy.checkpoint import load_policy
    from hinflow.train.online import online
    from hinflow.train.online_checkpoint import acting_weights

    out = tmp_path / "run"
    online(_online_cfg(tiny_pipeline, out, ema_decay=0.9))
    ck = torch.load(out / "checkpoint.pt", weights_only=False)
    assert ck["state"]["updates"] == 20 and int(ck["ema"]["n_averaged"]) == 20
    raw, avg = ck["policy"], acting_weights(ck)
    assert set(avg) == set(raw)
    assert any(not torch.equal(raw[k], avg[k]) for k in raw if raw[k].is_floating_point())
    exported, _ = load_policy(out / "policy.pt")
    for k, v in exported.state_dict().items():
        torch.testing.assert_close(v, avg[k], rtol=0, atol=0)

    cfg = _online_cfg(tiny_pipeline, out, ema_decay=0.9, resume=True)  # nothing left to run: state as saved
    online(cfg)
    after = torch.load(out / "checkpoint.pt", weights_only=False)
    for k, v in avg.items():
        torch.testing.assert_close(acting_weights(after)[k], v, rtol=0, atol=0)

    # a run started without the average, resumed with it: the average starts from the resumed weights
    plain = tmp_path / "plain"
    online(_online_cfg(tiny_pipeline, plain))
    online(_online_cfg(tiny_pipeline, plain, ema_decay=0.9, resume=True))
    ck = torch.load(plain / "checkpoint.pt", weights_only=False)
    for k, v in ck["policy"].items():
        torch.testing.assert_close(acting_weights(ck)[k], v, rtol=0, atol=0)
    with pytest.raises(HinflowError, match="ema-decay"):
        online(_online_cfg(tiny_pipeline, tmp_path / "bad", ema_decay=1.0))
