"""Rollouts in worker processes: same episodes as in-process acting, weights arrive with the documented lag."""
import numpy as np
import pytest
import torch


def _local_episode(env, actor, policy, state_dict, k, max_steps):
    from hinflow.train.acting import online_seed
    from hinflow.envs.rollout import run_episode

    policy.load_state_dict(state_dict)
    actor.rng = np.random.default_rng([0, k])
    actor.reset()
    return run_episode(env, actor, online_seed(0, k), max_steps)


@pytest.mark.sim
def test_worker_episodes_match_local_rollouts_with_one_episode_lag(tiny_pipeline):
    from hinflow.policy.checkpoint import load_policy
    from hinflow.train.acting import online_seed
    from hinflow.train.rollout_workers import RolloutWorkers
    from hinflow.envs import make_env
    from hinflow.eval.rollouts import build_actor

    torch.set_num_threads(1)
    p = tiny_pipeline
    policy, ckpt = load_policy(p["policy"])
    env = make_env(ckpt["task"], image_size=ckpt["env_image_size"])
    actor = build_actor(p["policy"], p["planner"], env, np.random.default_rng(0), 0.1, policy=policy, ckpt=ckpt)
    weights_a = {k: v.clone() for k, v in policy.state_dict().items()}
    weights_b = {k: v + 0.05 * torch.randn_like(v) if v.is_floating_point() else v for k, v in weights_a.items()}
    workers = RolloutWorkers(1, p["policy"], p["planner"], dict(noise_std=0.1), env_seed=lambda k: online_seed(0, k),
                             noise_seed=lambda k: [0, k], max_steps=8)
    try:
        policy.load_state_dict(weights_a)
        ep0 = workers.next(0, policy)  # episodes 0 and 1 leave with weights A
        policy.load_state_dict(weights_b)
        ep1 = workers.next(1, policy)  # episode 2 leaves with weights B
        ep2 = workers.next(2, policy)
        with pytest.raises(ValueError, match="episode 5 requested"):
            workers.next(5, policy)
    finally:
        workers.close()
    for k, ep, w in ((0, ep0, weights_a), (1, ep1, weights_a), (2, ep2, weights_b)):
        ref = _local_episode(env, actor, policy, w, k, 8)
        assert ep.seed == ref.seed == online_seed(0, k) and len(ep) == len(ref) == 8
        np.testing.assert_allclose(np.stack(ep.actions), np.stack(ref.actions), atol=1e-4)
    # the weights really differ in effect, so the comparison above can tell A from B
    other = _local_episode(env, actor, policy, weights_b, 1, 8)
    assert np.abs(np.stack(other.actions) - np.stack(ep1.actions)).max() > 1e-3
    env.close()


@pytest.mark.sim
def test_online_with_an_env_worker_runs_and_keeps_every_episode(tiny_pipeline, tmp_path):
    from hinflow.train.online import OnlineConfig, online

    p = tiny_pipeline
    summary = online(OnlineConfig(policy=p["policy"], planner=p["planner"], demos=p["demos"], out=tmp_path / "run",
                                  env_steps=60, episode_steps=20, utd=0.5, batch_size=4, eval_every=10_000,
                                  eval_episodes=2, threads=1, progress=False, env_workers=1))
    assert summary["episodes"] == 3 and summary["env_steps"] == 60 and summary["updates"] == 30
    # evaluations split their seeds with a helper process; the first one (pretrained weights) matches evaluating
    # the pretrained policy in one process
    from hinflow.eval.rollouts import evaluate

    assert (tmp_path / "run" / "eval.csv").read_text().count("\n") == 3  # header + start + end
    alone = evaluate(p["policy"], p["planner"], 2, 0, None, 0, progress=False, max_steps=20)  # as the run's
    start = summary["history"][0]
    assert start["env_steps"] == 0 and start["success_rate"] == alone["success_rate"]
    assert len(list((tmp_path / "run" / "buffer").glob("*.h5"))) == 3
