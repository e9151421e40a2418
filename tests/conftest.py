import os

import numpy as np
import pytest

os.environ.setdefault("HINFLOW_CACHE", os.path.join(os.path.dirname(__file__), "..", ".cache", "hinflow"))


@pytest.fixture(scope="session")
def place_sphere_env():
    """One ManiSkill env per test session: the first construction in a process costs ~7 s (renderer setup)."""
    from hinflow.envs import make_env

    env = make_env("maniskill/place-sphere")
    yield env
    env.close()


@pytest.fixture(scope="session")
def expert_episode(place_sphere_env):
    """A scripted PlaceSphere episode: the gripper and the sphere both move, and the wrist camera moves."""
    from hinflow.envs.rollout import run_episode
    from hinflow.experts import make_expert

    env = place_sphere_env
    holder = {}
    rng = np.random.default_rng(0)
    ep = run_episode(env, lambda o: holder["e"].act(), seed=3,
                     on_reset=lambda o: holder.update(e=make_expert(env.spec_.name, env, rng)),
                     stop_when=lambda ep: holder["e"].done)
    return ep
