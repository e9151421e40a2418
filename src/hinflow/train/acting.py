"""What the online loops share: their env seeds, where their episodes are acted (in this process or in worker
processes), their evaluations, and the success curve they keep on disk."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hinflow.compute import cpu_state_dict
from hinflow.envs.rollout import run_episode
from hinflow.eval.rollouts import EvalWorkers, build_actor, evaluate
from hinflow.train.rollout_workers import RolloutWorkers

EVAL_SEED0 = 0  # evaluation seeds 0 .. eval_episodes-1, the same at every evaluation
ONLINE_SEED0 = 3_000_000  # online episodes use their own seeds, disjoint from videos, demos and evaluation


def online_seed(run_seed: int, episode: int) -> int:
    return ONLINE_SEED0 + run_seed * 100_000 + episode


class OnlineActors:
    """The online phase's acting, for the weights in `acting` (the policy, or its weight average):
    `episode(k)` runs online episode k with exploration noise, `evaluate(n)` the noise-free evaluation on seeds
    EVAL_SEED0.. ; both stop at `episode_steps` if given. With `env_workers` = 0 both act here, in `env`;
    otherwise online episodes run in that many worker processes (hinflow.train.rollout_workers) and one more process runs half of each evaluation.
    Episode k draws its query points and noise from the stream [run_seed, k], here or in a worker, so the two
    ways differ only by the workers' weight lag."""

    def __init__(self, policy_path: Path, planner_path: Path | None, pre: dict, env, acting, device,
                 explore: dict, run_seed: int, env_workers: int, episode_steps: int | None, rng):
        self.env, self.acting, self.run_seed, self.episode_steps = env, acting, run_seed, episode_steps
        self.actor = self.workers = self.eval_helpers = None
        if env_workers == 0:
            self.actor = build_actor(policy_path, planner_path, env, rng, policy=acting, ckpt=pre, device=device,
                                     **explore)
        flow_noise = explore.get("flow_noise", 0.0)  # the paper perturbs the flows when evaluating too
        self.eval_actor = build_actor(policy_path, planner_path, env, np.random.default_rng(0), 0.0, policy=acting,
                                      ckpt=pre, device=device, flow_noise=flow_noise)
        if env_workers > 0:
            self.workers = RolloutWorkers(env_workers, policy_path, planner_path, explore,
                                          env_seed=lambda k: online_seed(run_seed, k), noise_seed=self.noise_seed,
                                          max_steps=episode_steps)
            # half of each evaluation, beside this process
            self.eval_helpers = EvalWorkers(1, policy_path, planner_path, {"flow_noise": flow_noise})

    def noise_seed(self, k: int) -> list[int]:
        return [self.run_seed, k]

    def episode(self, k: int):
        """Online episode k, acted with exploration noise to the horizon (or `episode_steps`)."""
        if self.workers is not None:
            return self.workers.next(k, self.acting)
        training = self.acting.training
        self.acting.eval()
        self.actor.rng = np.random.default_rng(self.noise_seed(k))
        self.actor.reset()
        ep = run_episode(self.env, self.actor, online_seed(self.run_seed, k), self.episode_steps)
        self.acting.train(training)
        return ep

    def evaluate(self, episodes: int) -> dict:
        training = self.acting.training
        self.acting.eval()
        weights = None if self.eval_helpers is None else cpu_state_dict(self.acting)
        res = evaluate(None, None, episodes, EVAL_SEED0, None, 0, progress=False, env=self.env,
                       actor=self.eval_actor, helpers=self.eval_helpers, weights=weights, max_steps=self.episode_steps)
        self.acting.train(training)
        return res

    def stop_rollouts(self) -> None:
        """Stop the rollout workers (their in-flight episodes are dropped), freeing their cores."""
        if self.workers is not None:
            self.workers.close()
            self.workers = None

    def close(self) -> None:
        self.stop_rollouts()
        if self.eval_helpers is not None:
            self.eval_helpers.close()
            self.eval_helpers = None


def plot_curve(history: list[dict], path: Path, title: str) -> None:
    import matplotlib  # imported when a curve is drawn: it costs start-up time everywhere else

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, ax = plt.subplots(figsize=(5, 3.2), dpi=120)
    ax.plot([h["env_steps"] for h in history], [h["success_rate"] for h in history], "o-")
    ax.set(xlabel="env steps", ylabel="success rate", ylim=(-0.02, 1.02), title=title)
    ax.xaxis.set_major_locator(MaxNLocator(5))  # matplotlib's default ran 5-digit tick labels together at this width
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def record_eval(out: Path, history: list[dict], title: str) -> None:
    """Rewrite eval.csv (one row per evaluation so far) and the success-curve PNG after an evaluation."""
    cols = [c for c in ("env_steps", "updates", "success_rate", "episodes") if c in history[0]]
    with open(out / "eval.csv", "w") as f:
        f.write(",".join(cols) + "\n")
        for h in history:
            f.write(",".join(str(h[c]) for c in cols) + "\n")
    plot_curve(history, out / "success_curve.png", title)
