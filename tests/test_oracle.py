"""The oracle planner (hinflow.planner.oracle): flows right by construction, from the scripted expert run ahead in a
copy of the simulator."""
import json
import shutil

import numpy as np
import pytest

pytestmark = pytest.mark.sim

TASK = "maniskill/place-sphere"


def _queries(env, obs, rng):
    from hinflow.tasks import get_task
    from hinflow.tracking.label import default_samplers

    samplers = default_samplers(get_task(TASK), env.body_names, env.image_size)
    return np.stack([samplers[v].sample(obs["seg"][v], rng) for v in ("third", "wrist")]) / env.image_size


def test_oracle_flows_are_the_flows_of_the_expert_going_on_from_the_same_state(place_sphere_env):
    """From states the expert passes through (approaching, carrying), the oracle's 16 steps are where the
    ground-truth tracker finds the same query points when the expert itself goes on in the acting env."""
    from hinflow.experts import make_expert
    from hinflow.planner.oracle import OraclePlanner
    from hinflow.tracking.base import Clip
    from hinflow.tracking.gt import GroundTruthTracker

    env = place_sphere_env
    oracle = OraclePlanner(env)
    obs, _ = env.reset(seed=3)
    expert = make_expert(TASK, env, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    observations, plans, phases = [obs], {}, []
    while not expert.done and len(observations) < 80:
        k = len(observations) - 1
        phases.append(expert.i)
        if expert.i in (0, 4) and k % 3 == 0:  # approaching the sphere; carrying it to the bin
            pts = _queries(env, obs, rng)
            plans[k] = (pts, oracle.predict_from_obs(obs, pts))
        obs, *_ = env.step(expert.act())
        observations.append(obs)
    ks = [k for k in plans if k + 16 < len(observations)]
    assert any(phases[k] == 0 for k in ks) and any(phases[k] == 4 for k in ks)
    for v, view in enumerate(("third", "wrist")):
        clip = Clip.from_observations(observations, view)
        size = clip.depth.shape[1]
        q = np.stack([plans[k][0][v] * size for k in ks])
        tracks, _ = GroundTruthTracker().track(clip, np.array(ks), q, 16)
        pred = np.stack([plans[k][1][v] for k in ks]) * size
        assert pred.shape == tracks[:, 1:].shape
        err = np.linalg.norm(pred - tracks[:, 1:], axis=-1)
        assert err.max() < 0.5, (view, err.max())  # pixels at the env's 128 px
        assert np.abs(pred - q[:, None]).max() > 5  # and the points did move
    assert oracle.stats["plans"] == len(plans) and oracle.stats["no_expert"] == 0
    oracle.close()


def test_the_camera_free_scene_arm_sets_the_joint_targets_mani_skills_own_controller_sets(place_sphere_env):
    """The copy's arm does its pose arithmetic with SAPIEN (hinflow.envs.maniskill_fast_arm); from the same states
    and actions it aims the joints where ManiSkill's controller does, and the acting env keeps ManiSkill's."""
    import torch
    from mani_skill.agents.controllers.pd_ee_pose import PDEEPosController

    from hinflow.envs.maniskill_fast_arm import SapienPoseArm
    from hinflow.experts import make_expert

    env = place_sphere_env
    fast, stock = env.physics_copy(), env.physics_copy(sapien_arm=False)
    arms = [ph.sim.agent.controller.controllers["arm"] for ph in (fast, stock)]
    assert type(arms[0]) is SapienPoseArm and type(arms[1]) is PDEEPosController
    assert type(env.sim.agent.controller.controllers["arm"]) is PDEEPosController
    obs, _ = env.reset(seed=5)
    expert, rng, checked = make_expert(TASK, env, np.random.default_rng(0)), np.random.default_rng(2), 0
    while not expert.done and checked < 40:
        action = expert.act()
        for ph in (fast, stock):
            ph.copy_from(env)
        poses = [arm.ee_pose_at_base.raw_pose for arm in arms]
        assert torch.allclose(poses[0], poses[1], atol=2e-6), poses
        probe = torch.as_tensor(rng.uniform(-1, 1, (1, 3)), dtype=torch.float32)  # any action, not just the expert's
        targets = []
        for arm in arms:
            arm.set_action(probe)
            targets.append(arm._target_qpos.clone())
        assert torch.allclose(targets[0], targets[1], atol=1e-5), targets
        assert torch.allclose(arms[0]._target_pose.raw_pose, arms[1]._target_pose.raw_pose, atol=2e-6)
        env.step(action)
        checked += 1
    assert checked >= 30
    fast.close()
    stock.close()


def test_oracle_gives_zero_motion_and_counts_it_where_no_expert_can_go_on(place_sphere_env):
    import torch

    from hinflow.planner.oracle import OraclePlanner

    env = place_sphere_env
    oracle = OraclePlanner(env)
    env.reset(seed=5)
    sim = env.sim
    pose = sim.obj.pose.raw_pose.clone()
    pose[0, :3] = torch.tensor([1.5, 0.0, -0.5])  # the sphere off the table: beside it, below its top
    sim.obj.set_pose(type(sim.obj.pose).create(pose))
    sim.obj.set_linear_velocity(torch.zeros(1, 3))
    obs, *_ = env.step(np.zeros(env.action_space.shape, np.float32))
    pts = _queries(env, obs, np.random.default_rng(0))
    flows = oracle.predict_from_obs(obs, pts)
    assert flows.shape == (2, 16, pts.shape[1], 2)
    np.testing.assert_array_equal(flows, np.repeat(pts[:, None], 16, 1).astype(np.float32))
    assert oracle.stats == {"plans": 1, "no_expert": 1, "seconds": oracle.stats["seconds"]}
    oracle.close()


def test_an_agent_on_oracle_flows_acts_and_refuses_to_be_saved(tiny_pipeline, place_sphere_env, tmp_path):
    from hinflow.errors import HinflowError
    from hinflow.eval.rollouts import build_actor

    env = place_sphere_env
    agent = build_actor(tiny_pipeline["policy"], "oracle", env, np.random.default_rng(0))
    obs, _ = env.reset(seed=2)
    agent.reset()
    action = agent(obs)
    assert action.shape == env.action_space.shape and np.isfinite(action).all()
    assert agent.planner.stats["plans"] == 1
    assert agent.last_flows.shape[:2] == (2, agent.cfg.flow_len + 1)
    with pytest.raises(HinflowError, match="oracle flows"):
        agent.save_pretrained(tmp_path / "agent")
    assert not (tmp_path / "agent").exists()
    agent.planner.close()


def test_the_oracle_needs_an_env_and_a_task_whose_expert_starts_from_any_state():
    from hinflow.errors import HinflowError
    from hinflow.experts import check_state_expert
    from hinflow.planner.checkpoint import load_planner

    with pytest.raises(HinflowError, match="live simulator"):
        load_planner("oracle")
    with pytest.raises(HinflowError, match="cannot start from an arbitrary state"):
        check_state_expert("maniskill/pull-cube-tool")


def test_hinflow_run_on_oracle_flows_end_to_end(tiny_pipeline, tmp_path):
    """No videos and no planner: pretraining, the online phase and the final evaluation act on oracle flows."""
    from hinflow.pipeline.report import report
    from hinflow.pipeline.run import RunConfig, run

    root = tmp_path / "root"
    shutil.copytree(tiny_pipeline["demos"], root / "data" / "place-sphere" / "demos")
    s = run(RunConfig(method="hinflow", preset="tiny", planner="oracle", root=root, threads=1, eval_workers=0,
                      collect_workers=1, online_steps=20, flow_noise=8.0))
    out = root / "runs" / "place-sphere" / "hinflow_oracle_seed0"
    assert (out / "summary.json").exists() and s["planner"] == "oracle"
    assert not (root / "data" / "place-sphere" / "videos").exists() and not (root / "planner").exists()
    assert json.loads((out / "online" / "config.json").read_text())["planner"] == "oracle"
    assert s["eval"]["oracle"]["plans"] > 0 and s["eval"]["flow_noise"] == 8.0
    assert s["agent"] is None and not (out / "agent").exists()
    rep = report(root / "runs", tmp_path / "report")
    assert "hinflow (oracle flows)" in json.loads((rep.parent / "report.json").read_text())["table"]


@pytest.mark.parametrize("method, match", [("bc", "acts on no planner flows"), ("atm-grid", "use a learned planner")])
def test_hinflow_run_refuses_oracle_flows_for_methods_they_do_not_fit(tmp_path, method, match):
    from hinflow.errors import HinflowError
    from hinflow.pipeline.run import RunConfig, run

    with pytest.raises(HinflowError, match=match):
        run(RunConfig(method=method, preset="tiny", planner="oracle", root=tmp_path / "root", threads=1))
    assert not (tmp_path / "root").exists()


def test_a_sweep_grid_over_oracle_flows_and_noise(tmp_path):
    from hinflow.errors import HinflowError
    from hinflow.pipeline.run import run_dir
    from hinflow.pipeline.sweep import SweepConfig, sweep_configs

    runs = sweep_configs(SweepConfig(methods=("hinflow",), seeds=(0,), root=tmp_path,
                                     grid=("planner=oracle", "flow_noise=0,8")), threads=1)
    assert [(r.planner, r.flow_noise) for r in runs] == [("oracle", 0), ("oracle", 8)]
    assert [run_dir(r).name for r in runs] == ["hinflow_oracle_seed0__planner=oracle_flow_noise=0",
                                               "hinflow_oracle_seed0__planner=oracle_flow_noise=8"]
    with pytest.raises(HinflowError, match="orcale: expected shipped, train, learned, oracle, or a planner folder"):
        sweep_configs(SweepConfig(methods=("hinflow",), root=tmp_path, grid=("planner=orcale",)), threads=1)
