import os

import numpy as np
import pytest

os.environ.setdefault("HINFLOW_CACHE", os.path.join(os.path.dirname(__file__), "..", ".cache", "hinflow"))


@pytest.fixture(scope="session")
def place_sphere_env():
    """One ManiSkill env per pytest run: the first construction in a process costs ~7 s (renderer setup)."""
    from hinflow.envs import make_env

    env = make_env("maniskill/place-sphere")
    yield env
    env.close()


def _expert_episode(env, seed: int):
    from hinflow.envs.rollout import run_episode
    from hinflow.experts import make_expert

    holder = {}
    rng = np.random.default_rng(0)
    return run_episode(env, lambda o: holder["e"].act(), seed=seed,
                       on_reset=lambda o: holder.update(e=make_expert(env.spec_.name, env, rng)),
                       stop_when=lambda ep: holder["e"].done)


@pytest.fixture(scope="session")
def expert_episode(place_sphere_env):
    """A scripted PlaceSphere episode: the gripper and the sphere both move, and the wrist camera moves."""
    return _expert_episode(place_sphere_env, seed=3)


@pytest.fixture(scope="session")
def tiny_pipeline(tmp_path_factory):
    """Two 64 px PlaceSphere demos, a tiny planner and a tiny pretrained HinFlow policy (seconds, not minutes)."""
    from hinflow.algos.bc import PretrainConfig, pretrain
    from hinflow.data.collect import collect
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.planner.train import TrainPlannerConfig, train_planner
    from hinflow.policy.configuration import PolicyConfig

    root = tmp_path_factory.mktemp("tiny")
    demos = root / "demos"
    collect("maniskill/place-sphere", 2, "demos", demos, image_size=64, progress=False)
    planner_cfg = TrainPlannerConfig(data=(demos,), out=root / "planner", steps=5, batch_size=8, val_fraction=0.0,
                                     model=PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2),
                                     progress=False, threads=1)
    train_planner(planner_cfg)
    policy_cfg = PolicyConfig(image_size=32, dim=32, spatial_depth=1, temporal_depth=1, heads=2, head_hidden=64,
                              conv_channels=8)
    pretrain(PretrainConfig(demos=demos, out=root / "policy", steps=5, batch_size=8, policy=policy_cfg,
                            planner=root / "planner" / "planner.pt", progress=False, threads=1))
    return {"root": root, "demos": demos, "planner": root / "planner" / "planner.pt", "policy": root / "policy" / "policy.pt"}


@pytest.fixture(scope="session")
def libero_butter_env():
    """The LIBERO Place Butter scene (needs `make libero`); building it costs ~15 s."""
    from hinflow.envs import make_env

    env = make_env("libero/place-butter")
    yield env
    env.close()


@pytest.fixture(scope="session")
def libero_butter_episode(libero_butter_env):
    """The scripted expert placing the butter from LIBERO's init state 0: gripper, butter and wrist camera move."""
    return _expert_episode(libero_butter_env, seed=0)
