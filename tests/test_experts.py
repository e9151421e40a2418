import numpy as np
import pytest

from conftest import _expert_episode

pytestmark = pytest.mark.sim


def test_pull_cube_tool_expert_pulls_a_cube_at_the_edge_of_reach():
    """On the stock task (the paper variant's cubes are all within easy reach), seed 41 puts the cube 0.83 m from the base, where the default grasp's pull position lies beyond FAR_REACH
    and the hook used to land on the cube and push it away; the expert must pull it inside the 0.6 m radius."""
    from hinflow.envs import make_env
    from hinflow.experts.maniskill_experts import _p

    env = make_env("maniskill/pull-cube-tool-v1")
    try:
        ep = _expert_episode(env, seed=41)
        base = _p(env.sim.agent.robot.get_links()[0].pose)  # the robot's base does not move
        cube = env.body_names.index("cube")
        start = float(np.hypot(*(ep.observations[0]["body_poses"][cube][:2, 3] - base[:2])))
        end = float(np.hypot(*(_p(env.sim.cube.pose) - base)[:2]))
    finally:
        env.close()
    assert start > 0.82  # the far state this test is about
    assert ep.succeeded and end < 0.6, f"cube ended {end:.3f} m from the base (success needs < 0.6)"


def test_fixed_timing_keeps_the_randomised_paths_without_random_speed_and_pauses():
    from hinflow.experts.waypoints import Waypoint, WaypointFollower

    wps = [Waypoint(lambda: np.array([0.1, 0.0, 0.0])), Waypoint(lambda: np.array([0.0, 0.1, 0.0]))]
    rngs = [np.random.default_rng(3), np.random.default_rng(3)]
    diverse = WaypointFollower(wps, tcp=lambda: np.zeros(3), rng=rngs[0], diverse=True)
    fixed = WaypointFollower(wps, tcp=lambda: np.zeros(3), rng=rngs[1], diverse=True, fixed_timing=True)
    assert fixed.speed_scale == 1.0 and not fixed.pauses.any()
    assert diverse.speed_scale < 1.0  # uniform(0.6, 1.0)
    # the same draws were made, so every later draw of the episode (offsets, noise) is the randomised expert's
    assert rngs[0].random() == rngs[1].random()
