"""Hybrid flows: oracle flows everywhere except near the gripper events, where a learned planner's are used (or the
converse), to measure which part of the learned flows costs the success.

A gripper event is a change of the scripted expert's gripper command. At each planning step the oracle
(hinflow.planner.oracle) runs the expert on from the current state; the step is *near an event* when the
expert's command changes within the next `k` steps of that plan, or changed within the last `k` planning steps of
the episode. `learned-at-events` acts on the learned planner's flows near events and on oracle flows elsewhere;
`oracle-at-events` the converse. `learned-third` and `learned-wrist` split by camera instead of by time: the
learned planner's flows on that view at every step, the oracle's on the other (k is 0 for them). The spec names
both parts, so it travels as a planner argument to every process that builds an actor:

    hybrid:<learned-at-events|oracle-at-events|learned-third|learned-wrist>:<k>:<learned planner folder or planner.pt>
"""
from __future__ import annotations

import time
from collections import deque

import numpy as np
import torch

from hinflow.data.datasets import push_padded, resize
from hinflow.envs.base import VIEWS
from hinflow.errors import HinflowError
from hinflow.planner.oracle import OraclePlanner

PREFIX = "hybrid:"
EVENT_KINDS = ("learned-at-events", "oracle-at-events")
VIEW_KINDS = {"learned-third": VIEWS.index("third"), "learned-wrist": VIEWS.index("wrist")}  # kind -> learned view
KINDS = EVENT_KINDS + tuple(VIEW_KINDS)
ERR_STEP, ERR_PX = 8, 128  # the learned plan's distance from the oracle's: at the step the policy reads last, px at 128


def is_hybrid(planner) -> bool:
    return planner is not None and str(planner).startswith(PREFIX)


def parse_hybrid(spec: str, need_path: bool = True) -> tuple[str, int, str]:
    """"hybrid:KIND:K[:PATH]" -> (kind, k, path or ""); one line naming what is wrong otherwise."""
    parts = str(spec).split(":", 3)
    kind, k = (parts[1] if len(parts) > 1 else ""), (parts[2] if len(parts) > 2 else "")
    path = parts[3] if len(parts) > 3 else ""
    if kind not in KINDS or not k.isdigit() or (need_path and not path):
        raise HinflowError(f"planner {spec!r}: expected hybrid:<{'|'.join(KINDS)}>:<k steps>"
                           f"{':<learned planner>' if need_path else '[:<learned planner>]'}")
    if kind in VIEW_KINDS and int(k) != 0:
        raise HinflowError(f"planner {spec!r}: {kind} splits by camera, not by time: its k is 0")
    return kind, int(k), path


def hybrid_spec(kind: str, k: int, learned) -> str:
    return f"{PREFIX}{kind}:{k}:{learned}"


class HybridPlanner:
    """Plans like the oracle (from the simulator's state: the agent calls predict_from_obs) and swaps in the
    learned planner's flows where `kind` says. `stats` counts the plans of each source."""

    is_oracle = True  # reads the simulator: built beside an env, never saved as a deployable agent

    def __init__(self, env, learned, kind: str, k: int, task_id: int):
        if kind not in KINDS:
            raise HinflowError(f"hybrid planner kind {kind!r}: expected one of {', '.join(KINDS)}")
        self.oracle = OraclePlanner(env)
        self.learned, self.kind, self.k, self.task_id = learned.eval(), kind, k, task_id
        self.env = env
        self.recent = deque(maxlen=k + 1)  # the expert's gripper command at this episode's last planning steps
        # A planner of several input frames reads the frames before the one it plans on, as the agent keeps them:
        # every observation planned on is kept (the agent plans at every step), the first one repeated.
        self.window = deque(maxlen=getattr(learned.cfg, "frames", 1))
        # compared: plans where both planners planned; err8_<view>: the sum over them of the learned plan's mean
        # distance from the oracle's at step ERR_STEP (px at 128 px), on the states the acting policy visits
        self.stats = {"plans": 0, "no_expert": 0, "seconds": 0.0, "learned": 0, "near_event": 0, "compared": 0,
                      **{f"err8_{v}": 0.0 for v in VIEWS}}

    def near_event(self) -> bool:
        """From the oracle's last plan: does the expert's gripper command change within k steps either side?"""
        commands = self.oracle.last_gripper
        if commands is None or not len(commands):  # no expert from here: no event to be near
            self.recent.clear()
            return False
        now = np.sign(commands[0])
        if self.env.elapsed_steps == 0:  # a new episode: its past holds no event
            self.recent.clear()
        self.recent.append(now)
        ahead = np.any(np.sign(commands[: self.k + 1]) != now)
        behind = len(set(self.recent)) > 1
        return bool(ahead or behind)

    @torch.no_grad()
    def predict_from_obs(self, obs: dict, points: np.ndarray) -> np.ndarray:
        """Query points (V, N, 2) in [0, 1] -> (V, horizon, N, 2) in [0, 1], from the oracle or the learned planner."""
        plan = self.oracle.predict_from_obs(obs, points)
        start = time.perf_counter()
        self.see(obs)
        if self.kind in VIEW_KINDS:  # no event window: near_event stays 0
            v = VIEW_KINDS[self.kind]
            learned = self.learned_plan(obs, points, plan)
            plan = plan.copy()
            plan[v] = learned[v]
            self.stats["learned"] += 1
        else:
            near = self.near_event()
            self.stats["near_event"] += near
            if near == (self.kind == "learned-at-events"):
                plan = self.learned_plan(obs, points, plan)
                self.stats["learned"] += 1
        for key in ("plans", "no_expert"):
            self.stats[key] = self.oracle.stats[key]
        self.stats["seconds"] = self.oracle.stats["seconds"] + time.perf_counter() - start
        return plan

    def see(self, obs: dict) -> None:
        """Keep `obs`'s frames (V, 3, H, W) at the learned planner's size; a new episode starts a new window."""
        size = self.learned.cfg.image_size
        img = np.stack([resize(obs["rgb"][v], size).transpose(2, 0, 1) for v in VIEWS])
        if self.env.elapsed_steps == 0:
            self.window.clear()
        push_padded(self.window, img)

    def learned_plan(self, obs: dict, points: np.ndarray, oracle_plan: np.ndarray) -> np.ndarray:
        """The learned planner's plan (V, H, N, 2) from the frames seen, cut to the oracle's horizon; its distance
        from the oracle's plan is added to the stats."""
        img = self.window[-1] if self.window.maxlen == 1 else np.stack(self.window, 1)  # (V, frames, 3, H, W)
        pred = self.learned.predict(torch.from_numpy(img), torch.from_numpy(points).float(),
                                    torch.full((len(VIEWS),), self.task_id),
                                    torch.arange(len(VIEWS))).numpy().astype(np.float32)[:, : oracle_plan.shape[1]]
        step = min(ERR_STEP, pred.shape[1]) - 1
        err = np.linalg.norm(pred[:, step] - oracle_plan[:, step], axis=-1).mean(-1) * ERR_PX  # (V,)
        self.stats["compared"] += 1
        for v, e in zip(VIEWS, err):
            self.stats[f"err8_{v}"] += float(e)
        return pred

    def to(self, device) -> "HybridPlanner":
        self.learned.to(device)
        return self

    def eval(self) -> "HybridPlanner":
        return self

    def close(self) -> None:
        self.oracle.close()
