"""An episode depends only on its seed: not on the episodes run before it in the same env, nor on the process."""
import multiprocessing as mp

import numpy as np
import pytest


def _expert_episode(env, seed: int) -> dict:
    from hinflow.experts import expert_episode

    ep = expert_episode(env, seed)
    return {"proprio": np.stack([o["proprio"] for o in ep.observations]), "actions": np.stack(ep.actions),
            "poses": np.stack([o["body_poses"] for o in ep.observations])}


def _first_in_a_fresh_worker(task: str, seed: int) -> dict:
    from hinflow.envs import make_env

    env = make_env(task)
    try:
        return _expert_episode(env, seed)
    finally:
        env.close()


def _assert_identical(a: dict, b: dict, what: str) -> None:
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=f"{k}: {what}")


@pytest.mark.sim
def test_maniskill_episode_is_the_same_first_after_others_and_in_a_worker(place_sphere_env):
    """PlaceSphere seed 5 drifted by up to 6e-6 after one other episode when the scene was only reset, not rebuilt (the
    bodies' solver state carried over); PullCubeTool seed 100019 flipped from failure to success after 19."""
    env = place_sphere_env
    names = list(env.body_names)
    with mp.get_context("spawn").Pool(1) as pool:
        first = pool.apply(_first_in_a_fresh_worker, ("maniskill/place-sphere", 5))
    _expert_episode(env, 1)
    after_other = _expert_episode(env, 5)
    _assert_identical(first, after_other, "seed 5 after seed 1 in the same env vs first in a fresh env")
    _assert_identical(after_other, _expert_episode(env, 5), "seed 5 run twice in a row")
    # the rebuilt scene keeps the bodies' segmentation ids, so points and masks still name the same bodies (and
    # the body poses above came from the rebuilt scene's bodies, or they would not match the fresh env's)
    assert env.body_names == names
