import numpy as np
import pytest

pytestmark = pytest.mark.sim


def test_pull_cube_tool_expert_pulls_a_cube_at_the_edge_of_reach():
    """Seed 41 puts the cube 0.83 m from the base, where the default grasp's pull position lies beyond FAR_REACH
    and the hook used to land on the cube and push it away; the expert must pull it inside the 0.6 m radius."""
    from hinflow.envs import make_env
    from hinflow.envs.rollout import run_episode
    from hinflow.experts import make_expert
    from hinflow.experts.maniskill_experts import _p

    env = make_env("maniskill/pull-cube-tool")
    holder = {}

    def on_reset(obs):
        holder["e"] = make_expert(env.spec_.name, env, np.random.default_rng(41))
        holder["base"] = _p(env.sim.agent.robot.get_links()[0].pose)
        holder["start"] = float(np.hypot(*(_p(env.sim.cube.pose) - holder["base"])[:2]))

    try:
        ep = run_episode(env, lambda o: holder["e"].act(), seed=41, on_reset=on_reset,
                         stop_when=lambda ep: holder["e"].done)
        end = float(np.hypot(*(_p(env.sim.cube.pose) - holder["base"])[:2]))
    finally:
        env.close()
    assert holder["start"] > 0.82  # the far state this test is about
    assert ep.succeeded and end < 0.6, f"cube ended {end:.3f} m from the base (success needs < 0.6)"
