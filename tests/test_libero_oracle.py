"""The oracle planner on LIBERO (hinflow.planner.oracle over hinflow.envs.libero_physics): plans are the scripted
expert's own continuation, made by playing the acting scene ahead on a copy of its state, which leaves the episode
as it was."""
import numpy as np
import pytest

pytestmark = [pytest.mark.sim, pytest.mark.libero]

TASKS = ["place-butter", "place-book", "hide-chocolate", "close-microwave"]
SEED = 2_000_000  # a demo placement: the plain expert's episode, which the oracle's expert is


def _queries(env, obs, rng):
    from hinflow.tracking.label import default_samplers

    samplers = default_samplers(env.spec_, env.body_names, env.image_size)
    return np.stack([samplers[v].sample(obs["seg"][v], rng) for v in ("third", "wrist")]) / env.image_size


def _observed(obs) -> list[np.ndarray]:
    return [obs[k][v] for k in ("rgb", "depth", "seg") for v in ("third", "wrist")] + [obs["body_poses"],
                                                                                        obs["proprio"]]


def test_plans_leave_the_libero_episode_bit_for_bit_as_it_was(libero_env):
    """The same expert episode through the grasp (the plans close the gripper, whose command ramp robosuite keeps in
    Python), with and without the oracle planning, holding or not, every third step: every observation equal."""
    from hinflow.experts import make_expert
    from hinflow.planner.oracle import OraclePlanner

    env = libero_env("libero/place-butter")

    def episode(oracle):
        obs, _ = env.reset(seed=SEED)
        expert = make_expert(env.spec_.name, env, np.random.default_rng(SEED))
        seen, rng = [_observed(obs)], np.random.default_rng(0)
        for t in range(60):
            if oracle is not None and t % 3 == 0:
                pts = _queries(env, obs, rng)
                oracle.predict_from_obs(obs, pts)
                oracle.plan_holding(obs, pts)
            obs, _, _, _, info = env.step(expert.act())
            seen.append(_observed(obs) + [np.array(info["success"])])
        return seen, expert

    oracle = OraclePlanner(env)
    planned, expert = episode(oracle)
    assert expert.i >= 3  # the episode got past the grasp ...
    assert (oracle.last_gripper < 0).any()  # ... and the plans closed the gripper
    plain, _ = episode(None)
    for a, b in zip(planned, plain):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    assert oracle.stats["plans"] == 20 and oracle.stats["no_expert"] == 0


@pytest.mark.parametrize("task", TASKS)
def test_libero_oracle_plans_are_the_expert_s_own_continuation(task, libero_env):
    """From the episode's first states (the approach) the oracle's 16 steps are where the ground-truth tracker finds
    the query points when the expert goes on in the acting scene; and the expert started from the state, rebuilt at
    every step of an episode as the oracle replans, finishes the task."""
    from hinflow.experts import expert_from_state, make_expert
    from hinflow.planner.oracle import OraclePlanner
    from hinflow.tracking.base import Clip
    from hinflow.tracking.gt import GroundTruthTracker

    env = libero_env(f"libero/{task}")
    oracle = OraclePlanner(env)
    obs, _ = env.reset(seed=SEED)
    expert = make_expert(env.spec_.name, env, np.random.default_rng(SEED))
    rng = np.random.default_rng(1)
    observations, plans = [obs], {}
    for k in range(20):
        if k in (0, 4):
            pts = _queries(env, obs, rng)
            plans[k] = (pts, oracle.predict_from_obs(obs, pts))
        obs, *_ = env.step(expert.act())
        observations.append(obs)
    ks = sorted(plans)
    for v, view in enumerate(("third", "wrist")):
        clip = Clip.from_observations(observations, view)
        q = np.stack([plans[k][0][v] * env.image_size for k in ks])
        tracks, _ = GroundTruthTracker().track(clip, np.array(ks), q, 16)
        pred = np.stack([plans[k][1][v] for k in ks]) * env.image_size
        err = np.linalg.norm(pred - tracks[:, 1:], axis=-1)
        assert err.max() < 0.5, (view, err.max())  # pixels at 128
        assert np.abs(pred - q[:, None]).max() > 3  # the points did move

    env.render_only({})  # the rest reads the simulator only
    try:  # the expert rebuilt from the state at every step, as the oracle replans, finishes the task
        env.reset(seed=SEED + 1)
        succeeded = False
        for _ in range(env.spec_.horizon):
            ahead = expert_from_state(env.spec_.name, env.sim, np.random.default_rng(0))
            assert ahead is not None
            obs, _, _, _, info = env.step(ahead.act())
            if info["success"]:
                succeeded = True
                break
    finally:
        env.render_only(None)
    assert succeeded


def test_the_libero_oracle_plans_zero_motion_where_the_object_is_off_the_table(libero_env):
    from hinflow.planner.oracle import OraclePlanner

    env = libero_env("libero/place-butter")
    oracle = OraclePlanner(env)
    env.reset(seed=SEED)
    sim = env.sim.sim
    joint = sim.model.body_jntadr[sim.model.body_name2id("butter_1_main")]
    adr = sim.model.jnt_qposadr[joint]
    sim.data.qpos[adr:adr + 3] = [1.5, 0.0, 0.1]  # beside the table, near the floor
    sim.forward()
    obs, *_ = env.step(np.zeros(env.action_space.shape, np.float32))
    pts = _queries(env, obs, np.random.default_rng(0))
    flows = oracle.predict_from_obs(obs, pts)
    np.testing.assert_array_equal(flows, np.repeat(pts[:, None], 16, 1).astype(np.float32))
    assert oracle.stats["no_expert"] == 1
