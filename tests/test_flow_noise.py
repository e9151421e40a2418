"""The paper's flow-perturbation study (appendix "Perturbation Analysis on Flow Plan"): the planner's flows bent
by Gaussian noise while acting and evaluating, never in the hindsight labels."""
import json

import numpy as np
import pytest
import torch

pytestmark = pytest.mark.sim


def test_flow_noise_bends_each_track_by_one_offset_ramped_over_the_horizon(tiny_pipeline, place_sphere_env):
    from hinflow.eval.rollouts import build_actor

    p = tiny_pipeline
    agent = build_actor(p["policy"], p["planner"], place_sphere_env, np.random.default_rng(0))
    obs, _ = place_sphere_env.reset(seed=4)
    agent.reset()
    plain = []
    for _ in range(2):  # without noise the plan draws nothing after its query points: the same plan twice
        agent.rng = np.random.default_rng(7)
        plain.append(agent.plan(obs))
    np.testing.assert_array_equal(plain[0], plain[1])
    agent.flow_noise = 16.0
    agent.rng = np.random.default_rng(7)
    noisy = agent.plan(obs)
    d = noisy - plain[0]  # (V, L + 1, N, 2)
    np.testing.assert_array_equal(d[:, 0], 0)  # the same query points, unmoved
    L, H = d.shape[1] - 1, agent.planner.cfg.horizon
    offset = d[:, L] * H / L  # the displacement at the end of the planner's horizon
    for i in range(1, L + 1):
        np.testing.assert_allclose(d[:, i], offset * i / H, atol=1e-6)  # one direction per point, ramped
    sigma = (offset * 128).std()
    assert 11 < sigma < 21, sigma  # ~100 points x 2 coordinates drawn with sigma 16 px at 128 px


def test_noise_reaches_the_acting_flows_but_never_the_hindsight_labels(tiny_pipeline, tmp_path, monkeypatch):
    import hinflow.train.online as online_mod
    from hinflow.data.hdf5 import read_episode
    from hinflow.tracking import GroundTruthTracker
    from hinflow.tracking.label import label_episode

    real = online_mod.relabel_in_hindsight
    seen = []

    def spy(ep, spec, body_names, samplers, tracker, rng, *args, **kw):
        state = dict(rng.bit_generator.state)
        data = real(ep, spec, body_names, samplers, tracker, rng, *args, **kw)
        again = np.random.default_rng()
        again.bit_generator.state = state
        seen.append((data, label_episode(ep.observations, samplers, GroundTruthTracker(), again)))
        return data

    monkeypatch.setattr(online_mod, "relabel_in_hindsight", spy)
    p = tiny_pipeline
    out = tmp_path / "noisy"
    cfg = online_mod.OnlineConfig(policy=p["policy"], planner=p["planner"], demos=p["demos"], out=out, env_steps=20,
                                  episode_steps=20, utd=0.5, batch_size=4, eval_every=10_000, eval_episodes=1,
                                  threads=1, progress=False, flow_noise=24.0)
    online_mod.online(cfg)
    assert json.loads((out / "config.json").read_text())["flow_noise"] == 24.0
    (data, truth), = seen
    stored = read_episode(out / "buffer" / "rollout_00000.h5")
    T, size = stored.num_steps, data.recorded_image_size  # the env's pixels
    for view in ("third", "wrist"):  # the labels are what the ground-truth tracker saw happen, nothing else
        np.testing.assert_allclose(stored.views[view].tracks, truth[view].tracks[:T] / size, atol=1e-6)
        np.testing.assert_array_equal(stored.views[view].tracks, data.views[view].tracks)
    # and the noise did act: the same run without it takes other actions
    out0 = tmp_path / "plain"
    seen.clear()
    online_mod.online(online_mod.OnlineConfig(**{**cfg.__dict__, "out": out0, "flow_noise": 0.0}))
    a0 = read_episode(out0 / "buffer" / "rollout_00000.h5").actions
    assert np.abs(stored.actions - a0).max() > 1e-3
    assert torch.load(out / "checkpoint.pt", weights_only=False)["config"]["flow_noise"] == 24.0


def test_hinflow_run_passes_the_noise_to_the_online_phase_and_the_final_evaluation(tiny_pipeline, tmp_path):
    from test_run_records import _root

    from hinflow.pipeline.run import RunConfig, run

    root = _root(tiny_pipeline, tmp_path)
    s = run(RunConfig(method="hinflow", preset="tiny", root=root, threads=1, eval_workers=0, collect_workers=1,
                      flow_noise=8.0, online_steps=20))
    run_dir = root / "runs" / "place-sphere" / "hinflow_seed0"
    assert json.loads((run_dir / "online" / "config.json").read_text())["flow_noise"] == 8.0
    assert s["eval"]["flow_noise"] == 8.0
    assert "flow_noise" not in json.loads((run_dir / "agent" / "config.json").read_text())  # the deployed agent: none
