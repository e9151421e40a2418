"""How sharp is a planner at the gripper events? Errors near each grasp and release, and event discrimination.

The grasp and release signal lives on a handful of points: the gripper's in the third-person view and the wrist
camera's grid. On held-out scripted-expert episodes (simulated live, with the diversity of the video set, and
16 steps of holding still once the expert is done, so that an event near the end has its continuation), at
each step where the expert's gripper command changes sign:

- the **achieved** continuation: where the query points sampled there go over the next 16 steps (ground truth);
- the **counterfactual** one: the same state played on in a camera-free copy of the scene with the arm still and
  the gripper command reversed (what would have happened had the gripper not closed, or not opened);
- the event is **discriminated** when the planner's prediction is closer to the achieved flows than to the
  counterfactual ones (mean pixel distance over the gripper and wrist points and the 16 steps).

What happened also moves the arm within the 16 steps (the expert lifts after grasping and rises after releasing),
and the counterfactual keeps it still, so a planner that gets the arm's motion right passes that test even if
its fingers and the object do nothing. The **arm-still** test isolates the gripper: the prediction must be
closer to the state played on with the arm still and the gripper *as commanded* than to the same with the
command reversed (the release probe's "release" against "hold"); the two differ only in the fingers and what
they hold.

Beside it, the planner's error on the same points at every step within ±8 steps of an event, at 4, 8 and 16
steps ahead, with zero motion and constant velocity as references. Pixels are at 128 px.
"""
from __future__ import annotations

import numpy as np
import torch

from hinflow.data.datasets import resize
from hinflow.envs import make_env
from hinflow.envs.base import VIEWS
from hinflow.errors import HinflowError
from hinflow.experts import make_expert
from hinflow.planner.evaluate import EVAL_PX, STEPS
from hinflow.planner.oracle import carry_points
from hinflow.tasks import get_task, task_index
from hinflow.tracking.base import Clip
from hinflow.tracking.gt import GroundTruthTracker
from hinflow.tracking.label import FLOW_HORIZON, default_samplers

WINDOW = 8  # steps either side of an event whose predictions count as "near" it
POLICY_STEPS = 8  # the flow steps a policy acts on (the paper's 8 of 16): both tests again over these alone
EVENT_SEED0 = 4_000_000  # held-out episodes: seeds disjoint from videos, demos, evaluation and online episodes


def command_events(commands: np.ndarray) -> list[tuple[int, str]]:
    """Gripper commands per step (+ open, - closed) -> [(t, "grasp" | "release")] where the sign changes at t."""
    sign = np.sign(np.asarray(commands, np.float64))
    return [(t, "grasp" if sign[t] < 0 else "release") for t in range(1, len(sign))
            if sign[t] != 0 and sign[t - 1] != 0 and sign[t] != sign[t - 1]]


def distance(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """Mean pixel distance (at 128 px) between flows (V, H, N, 2) in [0, 1] over the points mask (V, N) selects."""
    d = np.linalg.norm(a - b, axis=-1) * EVAL_PX  # (V, H, N)
    return float(d.transpose(0, 2, 1)[mask].mean())


def discriminates(pred: np.ndarray, achieved: np.ndarray, counterfactual: np.ndarray, mask: np.ndarray) -> bool:
    return distance(pred, achieved, mask) < distance(pred, counterfactual, mask)


def _errors(pred: np.ndarray, gt: np.ndarray, vis: np.ndarray) -> dict:
    """pred, gt (M, H, P, 2) in [0, 1], vis (M, H, P) -> mean error at STEPS over visible positions."""
    err = np.linalg.norm(pred - gt, axis=-1) * EVAL_PX
    return {f"px_err_at_{s}": float(err[:, s - 1][vis[:, s - 1]].mean()) if vis[:, s - 1].any() else None
            for s in STEPS}


def has_event_metrics(task: str) -> bool:
    """Whether `task` can be simulated for them: a simulated task whose scene state can be played on (ManiSkill's
    camera-free copy, LIBERO's hinflow.envs.libero_physics)."""
    return get_task(task).backend in ("maniskill", "libero")


def _arm_still(physics, env, obs, pts: np.ndarray, mounts: dict, rot: int, gripper: float) -> np.ndarray:
    """Flows (V, H, N, 2) in [0, 1] of the query points `pts` over FLOW_HORIZON steps played on from env's state
    in the camera-free copy, with the arm still and the gripper command held at `gripper`."""
    physics.copy_from(env)
    still = np.r_[np.zeros(3 + rot), gripper].astype(np.float32)
    poses = physics.play(lambda: still, FLOW_HORIZON)
    return np.stack([carry_points(obs, v, pts[i], poses, mounts[v]) for i, v in enumerate(VIEWS)])


@torch.no_grad()
def evaluate_events(planner, task: str, episodes: int, seed0: int = EVENT_SEED0, image_size: int = 128,
                    task_id: int | None = None, fixed_timing: bool = True) -> dict:
    """The planner's event metrics over `episodes` held-out expert episodes of `task` (a simulated task).
    `fixed_timing`: the expert's paths without its random speed scale and pauses, as `collect` records videos
    by default; False: with them (`collect --no-fixed-timing`)."""
    spec = get_task(task)
    if not has_event_metrics(task):
        raise HinflowError(f"{task}: the gripper-event metrics simulate ManiSkill and LIBERO tasks only")
    env = make_env(task, image_size=image_size)
    physics = env.physics_copy()
    mounts = {view: env.camera_mount(view) for view in VIEWS}
    samplers = default_samplers(spec, env.body_names, image_size)
    gripper = next(b.count for b in spec.bodies if b.name == "gripper")  # the task-centric sampler draws them first
    mask = np.zeros((len(VIEWS), samplers["third"].num_points), bool)  # the points the events live on
    mask[0, :gripper] = True  # the third view's gripper points
    mask[1] = True  # the wrist grid (as many points as the task-centric set, as the planner takes both views)
    task_id = task_index(spec.name) if task_id is None else task_id
    rot = len(spec.rotation_dofs)
    size = planner.cfg.image_size
    H = FLOW_HORIZON
    rows, near_gt, near_vis = [], [], []
    near: dict[str, list] = {"planner": [], "zero_motion": [], "constant_velocity": []}
    for k in range(episodes):
        seed = seed0 + k
        rng = np.random.default_rng(seed)
        obs, _ = env.reset(seed=seed)
        expert = make_expert(spec.name, env, rng, diverse=True, fixed_timing=fixed_timing)
        observations, commands, queries, preds, counter, arm_still = [obs], [], [], [], {}, {}
        window = []  # the planner's last input frames, oldest first
        done_for = 0  # steps since the expert finished: it holds still for a horizon, so a late event has its 16 steps
        while done_for < H and len(commands) < spec.horizon:
            action = expert.act()
            done_for += expert.done
            pts = np.stack([samplers[v].sample(obs["seg"][v], rng) for v in VIEWS]) / image_size
            img = np.stack([resize(obs["rgb"][v], size).transpose(2, 0, 1) for v in VIEWS])
            window = (window + [img])[-planner.cfg.frames:] if window else [img] * planner.cfg.frames
            img = torch.from_numpy(np.stack(window, 1) if planner.cfg.frames > 1 else img)  # (V, frames, 3, H, W)
            preds.append(planner.predict(img, torch.from_numpy(pts).float(), torch.full((len(VIEWS),), task_id),
                                         torch.arange(len(VIEWS))).numpy())
            queries.append(pts)
            t = len(commands)
            if commands and np.sign(action[-1]) != np.sign(commands[-1]):  # an event: play the arm still from here
                counter[t] = _arm_still(physics, env, obs, pts, mounts, rot, commands[-1])  # the command reversed
                arm_still[t] = _arm_still(physics, env, obs, pts, mounts, rot, action[-1])  # ... and as commanded
            commands.append(float(action[-1]))
            obs, *_ = env.step(action)
            observations.append(obs)
        T = len(commands)
        tracks, vis, past = [], [], []
        tracker = GroundTruthTracker()
        for i, v in enumerate(VIEWS):
            clip = Clip.from_observations(observations, v)
            q = np.stack([qq[i] for qq in queries]) * image_size
            tr, vi = tracker.track(clip, np.arange(T), q, H)
            pa, pv = tracker.track(clip, np.arange(T), q, 1, offsets=np.array([-1]))
            tracks.append(tr[:, 1:] / image_size)
            vis.append(vi[:, 1:])
            past.append(np.where(pv[:, 0, :, None], pa[:, 0], q) / image_size)  # at t = 0: no motion before
        tracks, vis, past = np.stack(tracks, 1), np.stack(vis, 1), np.stack(past, 1)  # (T, V, H, N, 2), ..., (T, V, N, 2)
        queries = np.stack(queries)  # (T, V, N, 2)
        refs = {"zero_motion": np.repeat(queries[:, :, None], H, 2),  # (T, V, H, N, 2)
                "constant_velocity": queries[:, :, None] + np.arange(1, H + 1)[None, None, :, None, None]
                * (queries - past)[:, :, None]}
        events = [(t, kind) for t, kind in command_events(commands) if t + H < T]
        for t, kind in events:
            pred, achieved = preds[t], tracks[t]
            rows.append({"seed": seed, "t": t, "kind": kind,
                         "to_achieved_px": distance(pred, achieved, mask),
                         "to_counterfactual_px": distance(pred, counter[t], mask),
                         "achieved_vs_counterfactual_px": distance(achieved, counter[t], mask),
                         "discriminated": discriminates(pred, achieved, counter[t], mask),
                         **{f"{name}_discriminated": discriminates(ref[t], achieved, counter[t], mask)
                            for name, ref in refs.items()},
                         **{f"{k}_first_{POLICY_STEPS}": discriminates(pred[:, :POLICY_STEPS], ref[:, :POLICY_STEPS],
                                                                       counter[t][:, :POLICY_STEPS], mask)
                            for k, ref in (("discriminated", achieved), ("arm_still_discriminated", arm_still[t]))},
                         "arm_still_vs_counterfactual_px": distance(arm_still[t], counter[t], mask),
                         "arm_still_discriminated": discriminates(pred, arm_still[t], counter[t], mask),
                         **{f"{name}_arm_still_discriminated": discriminates(ref[t], arm_still[t], counter[t], mask)
                            for name, ref in refs.items()}})
            for s in range(max(0, t - WINDOW), min(T - H, t + WINDOW + 1)):
                near["planner"].append(preds[s].transpose(0, 2, 1, 3)[mask])  # (P, H, 2): the masked points
                for name, ref in refs.items():
                    near[name].append(ref[s].transpose(0, 2, 1, 3)[mask])
                near_gt.append(tracks[s].transpose(0, 2, 1, 3)[mask])
                near_vis.append(vis[s].transpose(0, 2, 1)[mask])
    env.close()
    physics.close()
    if not rows:
        return {"episodes": episodes, "events": 0}

    def frac(rs, key="discriminated"):
        return float(np.mean([r[key] for r in rs])) if rs else None

    def stack(parts):  # every (step, point) pair near an event as one sample: (1, H, P, ...)
        return np.swapaxes(np.concatenate(parts)[None], 1, 2)

    gt, nvis = stack(near_gt), stack(near_vis)
    return {
        "episodes": episodes, "seeds": f"{seed0}..{seed0 + episodes - 1}", "events": len(rows),
        "expert_timing": "fixed" if fixed_timing else "random",
        "discrimination": frac(rows),
        "discrimination_by_kind": {kind: frac([r for r in rows if r["kind"] == kind]) for kind in ("grasp", "release")},
        **{f"{name}_discrimination": frac(rows, f"{name}_discriminated") for name in ("zero_motion", "constant_velocity")},
        "achieved_vs_counterfactual_px": float(np.mean([r["achieved_vs_counterfactual_px"] for r in rows])),
        "arm_still_discrimination": frac(rows, "arm_still_discriminated"),
        "arm_still_discrimination_by_kind": {kind: frac([r for r in rows if r["kind"] == kind], "arm_still_discriminated")
                                             for kind in ("grasp", "release")},
        **{f"{name}_arm_still_discrimination": frac(rows, f"{name}_arm_still_discriminated")
           for name in ("zero_motion", "constant_velocity")},
        "arm_still_vs_counterfactual_px": float(np.mean([r["arm_still_vs_counterfactual_px"] for r in rows])),
        f"first_{POLICY_STEPS}_steps": {  # what the policy sees of a plan
            f"{name}_by_kind": {kind: frac([r for r in rows if r["kind"] == kind], f"{key}_first_{POLICY_STEPS}")
                                for kind in ("grasp", "release")}
            for name, key in (("discrimination", "discriminated"), ("arm_still_discrimination", "arm_still_discriminated"))},
        "near_events": {**{name: _errors(stack(parts), gt, nvis) for name, parts in near.items()},
                        "window": WINDOW, "points": "third-person gripper points and the wrist grid"},
        "rows": rows,
    }
