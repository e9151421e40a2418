"""Perturbed oracle flows (hinflow.planner.perturbed): late plans, one bias per plan or per episode, noise accumulated
along tracks, grasps and releases blurred."""
import re

import numpy as np
import pytest

from hinflow.errors import HinflowError
from hinflow.planner.perturbed import parse_perturbed, perturb, perturbed_spec


def _plan(V=2, H=16, N=5):
    rng = np.random.default_rng(0)
    points = rng.uniform(0.2, 0.8, (V, N, 2)).astype(np.float32)
    steps = np.arange(1, H + 1)[None, :, None, None] * 0.01
    return points, (points[:, None] + steps).astype(np.float32)


def test_a_lagged_plan_stands_still_for_k_steps_then_moves_as_the_oracle_did():
    points, plan = _plan()
    late = perturb(plan, points, "lag", 4, None)
    assert late.shape == plan.shape
    np.testing.assert_array_equal(late[:, :4], np.repeat(points[:, None], 4, 1))
    np.testing.assert_array_equal(late[:, 4:], plan[:, :12])
    np.testing.assert_array_equal(perturb(plan, points, "lag", 0, None), plan)


def test_a_bias_is_one_offset_per_view_shared_by_every_point_and_growing_along_the_plan():
    points, plan = _plan(N=7)
    bent = perturb(plan, points, "bias", 8, np.random.default_rng(1)) - plan
    assert np.allclose(bent, bent[:, :, :1], atol=1e-6)  # the same for every point of a view (float32 sums)
    assert not np.allclose(bent[0], bent[1])  # one draw per view
    np.testing.assert_allclose(bent[:, 7], bent[:, 15] * 8 / 16, atol=1e-6)  # step i gets i / H of it
    sizes = [np.abs(perturb(plan, points, "bias", 8, np.random.default_rng(s)) - plan)[:, -1].mean() * 128
             for s in range(400)]
    assert np.mean(sizes) == pytest.approx(8 * np.sqrt(2 / np.pi), rel=0.1)  # |N(0, 8 px)| at the last step


def test_a_walk_accumulates_independent_steps_so_its_spread_grows_as_the_root_of_the_step():
    points, plan = _plan(V=2, H=16, N=4000)
    bent = (perturb(plan, points, "walk", 2, np.random.default_rng(2)) - plan) * 128
    spread = bent.std(axis=(0, 2, 3))
    np.testing.assert_allclose(spread, 2 * np.sqrt(np.arange(1, 17)), rtol=0.05)
    again = (perturb(plan, points, "walk", 2, np.random.default_rng(2)) - plan) * 128
    np.testing.assert_array_equal(bent, again)  # drawn only from the generator it is given


def test_perturbed_specs_parse_name_their_runs_and_are_refused_in_one_line_when_wrong(tmp_path):
    from hinflow.pipeline.run import RunConfig, budget, choose_planner, planner_record, run_dir

    assert parse_perturbed("perturbed:lag:4:oracle") == ("lag", 4.0, "oracle")
    assert parse_perturbed("perturbed:walk:1.5:hybrid:learned-at-events:2:x") == (
        "walk", 1.5, "hybrid:learned-at-events:2:x")
    assert perturbed_spec("bias", 8.0, "oracle") == "perturbed:bias:8:oracle"
    assert parse_perturbed("perturbed:blur:0.5:oracle") == ("blur", 0.5, "oracle")
    for bad in ("perturbed:lag:2.5:oracle", "perturbed:shake:2:oracle", "perturbed:bias:-1:oracle", "perturbed:bias:2",
                "perturbed:blur:1.5:oracle"):
        with pytest.raises(HinflowError, match=re.escape("expected perturbed:<lag|bias|walk|held|blur>")):
            parse_perturbed(bad)
    cfg = RunConfig(planner="perturbed:lag:4:oracle", root=tmp_path)
    assert run_dir(cfg).name == "hinflow_oracle-lag4_seed0"
    source, spec = choose_planner(cfg, budget(cfg))
    assert (source, str(spec)) == ("perturbed", "perturbed:lag:4:oracle")
    assert planner_record(source, spec) == {"source": "perturbed", "name": "lag:4:oracle", "path": None,
                                            "sha256": None, "spec": "perturbed:lag:4:oracle"}
    with pytest.raises(HinflowError, match="bend oracle or hybrid flows"):
        RunConfig(planner="perturbed:lag:4:shipped")


@pytest.mark.sim
def test_an_agent_on_perturbed_oracle_flows_draws_the_bend_from_its_own_generator(tiny_pipeline, place_sphere_env):
    from hinflow.eval.rollouts import build_actor

    env = place_sphere_env
    flows = []
    for spec, seed in (("oracle", 0), ("perturbed:walk:4:oracle", 0), ("perturbed:walk:4:oracle", 0),
                       ("perturbed:walk:4:oracle", 1)):
        agent = build_actor(tiny_pipeline["policy"], spec, env, np.random.default_rng(seed))
        obs, _ = env.reset(seed=3)
        agent.reset()
        agent(obs)
        flows.append(agent.last_flows)
        agent.planner.close()
    np.testing.assert_array_equal(flows[1], flows[2])  # the same agent seed: the same bend
    assert not np.array_equal(flows[1], flows[3]) and not np.array_equal(flows[0], flows[1])
    np.testing.assert_array_equal(flows[0][:, 0], flows[1][:, 0])  # the query points themselves stay


class _FakeOracle:
    """Plans from a fake simulator: one straight plan, and a gripper event ahead where told."""

    is_oracle = True

    def __init__(self, plan, hold, gripper):
        self.plan, self.hold, self.last_gripper = plan, hold, gripper
        self.env = type("Env", (), {"elapsed_steps": 0})()
        self.stats = {"plans": 0}

    def predict_from_obs(self, obs, points):
        self.stats["plans"] += 1
        return self.plan

    def plan_holding(self, obs, points):
        return self.hold


def test_a_held_bias_is_drawn_at_each_episodes_first_plan_and_kept_for_all_its_plans():
    from hinflow.planner.perturbed import PerturbedPlanner

    points, plan = _plan(N=6)
    oracle = _FakeOracle(plan, None, None)
    bent = PerturbedPlanner(oracle, "held", 8)
    rng = np.random.default_rng(3)
    first = bent.predict_from_obs({}, points, rng) - plan
    assert np.allclose(first, first[:, :, :1], atol=1e-6) and np.abs(first).max() > 0  # one offset per view
    for t in (1, 5, 60):
        oracle.env.elapsed_steps = t
        np.testing.assert_allclose(bent.predict_from_obs({}, points, rng) - plan, first, atol=1e-7)
    oracle.env.elapsed_steps = 0  # the next episode
    assert not np.allclose(bent.predict_from_obs({}, points, rng) - plan, first, atol=1e-4)


def test_a_blurred_plan_averages_the_act_and_hold_continuations_only_where_an_event_lies_ahead():
    from hinflow.planner.perturbed import PerturbedPlanner

    points, plan = _plan()
    hold = plan + 0.05
    oracle = _FakeOracle(plan, hold, np.ones(16, np.float32))  # no event ahead
    bent = PerturbedPlanner(oracle, "blur", 0.25)
    np.testing.assert_array_equal(bent.predict_from_obs({}, points), plan)
    oracle.last_gripper = np.r_[np.ones(5), -np.ones(11)].astype(np.float32)  # a grasp 5 steps ahead
    np.testing.assert_allclose(bent.predict_from_obs({}, points), 0.75 * plan + 0.25 * hold, atol=1e-6)
    assert bent.stats == {"plans": 2, "blurred": 1}
    with pytest.raises(HinflowError, match="bends the oracle only"):
        PerturbedPlanner(type("Hybrid", (), {"is_oracle": True})(), "blur", 0.5)


@pytest.mark.sim
def test_the_oracles_hold_continuation_differs_from_its_plan_only_where_the_expert_grasps_or_releases(place_sphere_env):
    from hinflow.experts import make_expert
    from hinflow.planner.oracle import OraclePlanner
    from hinflow.planner.perturbed import event_ahead

    env = place_sphere_env
    oracle = OraclePlanner(env)
    obs, _ = env.reset(seed=3)
    expert = make_expert("maniskill/place-sphere", env, np.random.default_rng(0))
    points = np.stack([np.random.default_rng(1).uniform(0.2, 0.8, (20, 2))] * 2).astype(np.float32)
    seen = {True: 0, False: 0}
    while not expert.done and env.elapsed_steps < 120 and min(seen.values()) < 2:
        plan = oracle.predict_from_obs(obs, points)
        ahead = event_ahead(oracle.last_gripper)
        if ahead or env.elapsed_steps % 10 == 0:
            gripper = oracle.last_gripper.copy()
            hold = oracle.plan_holding(obs, points)
            np.testing.assert_array_equal(oracle.last_gripper, gripper)  # still the acting plan's
            assert np.array_equal(hold, plan) == (not ahead), env.elapsed_steps
            seen[ahead] += 1
        obs, *_ = env.step(expert.act())
    assert seen[True] >= 2 and seen[False] >= 2
    assert oracle.stats["plans"] == env.elapsed_steps
    oracle.close()
