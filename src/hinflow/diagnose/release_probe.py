"""Can flows make the policy let go (or grasp), and does the planner ask it to? Counterfactual flows at chosen steps.

The first policy acts on each evaluation seed (planner flows, no noise, as `hinflow eval` acts; or, with
`expert`, the scripted expert acts and the policies only watch). At each chosen step t the episode is replayed
to t and fixed 16-step continuations are played from that state: "release" (arm still, gripper opens), "hold"
(arm still, gripper closed) and "lower" (arm down 1 cm per step, gripper closed). Each continuation's
ground-truth flows from the query points the actor sampled at t are what hindsight relabelling would store had
the policy done that. Every policy given is then asked for its action chunk at t with the planner's flows and
with each continuation's flows (same frames and proprio): its gripper command (+1 open, -1 closed) says whether
flows alone make it let go (or, at the grasp, close); the planner's distance to each continuation's flows
(pixels at 128 px, mean over points and the policy's flow steps) says which one the planner asked for.
PlaceSphere only (either variant).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from hinflow.diagnose.output import check_out, write_result
from hinflow.diagnose.stages import check_place_sphere, sphere_state
from hinflow.envs import make_env
from hinflow.envs.base import VIEWS
from hinflow.envs.rollout import run_episode
from hinflow.errors import HinflowError
from hinflow.eval.rollouts import build_actor
from hinflow.experts import make_expert
from hinflow.options import MaybePath
from hinflow.policy.checkpoint import load_policy
from hinflow.tracking.base import Clip
from hinflow.tracking.gt import GroundTruthTracker


@dataclass
class ReleaseProbeConfig:
    policies: tuple[Path, ...]  # the first one acts (unless expert); all are asked
    seeds: tuple[int, ...]  # evaluation seeds of the episodes
    planner: MaybePath = None  # default: the one recorded in the first policy
    steps: tuple[int, ...] = ()  # steps t at which to ask
    expert: bool = False  # the scripted expert acts instead of the first policy
    over_bin: int = 0  # ask at this many evenly spaced steps of each episode holding the sphere over the bin
    around_grasp: tuple[int, ...] = ()  # with expert: also ask at these offsets from the step it closes the gripper
    around_release: tuple[int, ...] = ()  # with expert: also ask at these offsets from the step it opens the gripper
    out: MaybePath = None  # JSON file to write (default: print only)


HORIZON = 16
CONTINUATIONS = {"release": (0.0, 0.0, 0.0, 1.0), "hold": (0.0, 0.0, 0.0, -1.0), "lower": (0.0, 0.0, -0.1, -1.0)}


def replay(env, seed: int, actions) -> list[dict]:
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, *_ = env.step(a)
        out.append(obs)
    return out


def continuation_flows(env, seed, actions, queries: np.ndarray, action, n_flow: int) -> tuple[np.ndarray, dict]:
    """Replay `actions`, then hold `action` for HORIZON steps; ground-truth flows (V, n_flow, N, 2) in [0, 1] of
    `queries` (V, N, 2) pixels, and the state HORIZON steps later."""
    obs = replay(env, seed, actions)
    start = obs[-1]
    for _ in range(HORIZON):
        o, *_ = env.step(np.asarray(action, np.float32))
        obs.append(o)
    clip_obs = obs[len(actions):]
    flows = []
    for v, view in enumerate(VIEWS):
        tracks, _ = GroundTruthTracker().track(Clip.from_observations(clip_obs, view), np.array([0]), queries[v][None],
                                               HORIZON)
        flows.append(tracks[0, :n_flow] / env.image_size)
    return np.stack(flows).astype(np.float32), {"start": start, "end": obs[-1]}


def replay_error(a, b) -> float:
    """Largest distance (m) between two observations' body positions and TCP positions."""
    bodies = np.abs(a["body_poses"][:, :3, 3] - b["body_poses"][:, :3, 3]).max()
    return float(max(bodies, np.abs(a["tcp_pos"] - b["tcp_pos"]).max()))


def over_bin_closed(obs, body_names) -> bool:
    """The sphere lifted (centre above 4 cm; it rests at 2 cm), within 4 cm (xy) of the bin's centre, fingers shut on it."""
    st = sphere_state(obs, body_names)
    return st["sphere_z_m"] > 0.04 and st["sphere_bin_xy_m"] < 0.04 and st["finger_opening_m"] < 0.05


def flow_distance(a: np.ndarray, b: np.ndarray, groups: dict) -> dict:
    """Mean distance (pixels at 128 px) over the flow steps after the query, per point group."""
    d = np.linalg.norm(a[:, 1:] - b[:, 1:], axis=-1) * 128  # (V, L, N)
    return {name: round(float(d[v, :, sl].mean()), 2) for name, (v, sl) in groups.items()}


def probe_episode(env, actor, policies, seed: int, args: "ReleaseProbeConfig", groups) -> list[dict]:
    actor.reset()
    actor.rng = np.random.default_rng(seed)  # as hinflow eval samples the query points of seed `seed`
    inputs = {}

    def act(obs):
        a = actor(obs)
        inputs[len(inputs)] = {k: v.copy() for k, v in actor.last_inputs.items()}
        return a

    release = grasp = None
    if args.expert:  # the scripted expert acts; the actor only builds the inputs (its action is dropped)

        expert = {}

        def on_reset(_obs):
            expert["e"] = make_expert(policies[0][1]["task"], env, np.random.default_rng(seed))

        ep = run_episode(env, lambda obs: (act(obs), expert["e"].act())[1], seed, on_reset=on_reset)
        g = np.array([a[-1] for a in ep.actions])
        release = int(np.argmax((g[1:] > 0) & (g[:-1] < 0))) + 1  # the first step the expert opens after grasping
        grasp = int(np.argmax(g < 0))  # the first step it closes the gripper
        steps = sorted(set(list(args.steps) + [release + o for o in args.around_release] + [grasp + o for o in args.around_grasp]))
    elif args.over_bin:  # the whole evaluation episode, then a few of its steps holding the sphere over the bin
        ep = run_episode(env, act, seed, stop_when=lambda e: e.success[-1])
        held = [t for t in range(len(ep)) if over_bin_closed(ep.observations[t], env.body_names)]
        picks = np.linspace(0, len(held) - 1, args.over_bin).round().astype(int) if held else []
        steps = sorted(set(list(args.steps) + [held[i] for i in picks]))
    else:
        steps = sorted(args.steps)
        ep = run_episode(env, act, seed, max_steps=max(steps) + 1)
    if any(t < 0 or t >= len(ep) for t in steps):
        raise HinflowError(f"seed {seed}: the episode has {len(ep)} steps; cannot ask at steps {steps}")
    rows = []
    for t in steps:
        x = inputs[t]
        planned = x["flows"]
        queries = planned[:, 0] * env.image_size
        row = {"seed": seed, "t": t, "offset_from_expert_release": None if release is None else t - release,
               "offset_from_expert_grasp": None if grasp is None else t - grasp,
               "state": sphere_state(ep.observations[t], env.body_names), "succeeded_before_t": bool(any(ep.success[:t])),
               "planner_vs": {}, "after_16_steps": {}, "asked": {}}
        flows = {"planner": planned}
        for name, a in CONTINUATIONS.items():
            flows[name], ends = continuation_flows(env, seed, ep.actions[:t], queries, a, planned.shape[1])
            # PhysX is not bit-exact across resets once contacts are involved: accept a replayed state within 1 mm
            err = replay_error(ends["start"], ep.observations[t])
            row.setdefault("replay_error_m", {})[name] = round(err, 6)
            if err > 1e-3:
                raise HinflowError(f"replaying seed {seed} to step {t} drifted {err * 1000:.1f} mm from the rollout")
            row["planner_vs"][name] = flow_distance(planned, flows[name], groups)
            row["after_16_steps"][name] = sphere_state(ends["end"], env.body_names)
        # which view's planner flows keep the gripper shut: swap one view for the release continuation's
        flows["release third, planner wrist"] = np.stack([flows["release"][0], planned[1]])
        flows["planner third, release wrist"] = np.stack([planned[0], flows["release"][1]])
        for path, (pol, _) in zip(args.policies, policies):
            asked = {}
            for name, f in flows.items():
                batch = {k: torch.as_tensor(v)[None] for k, v in {**x, "flows": f}.items()}
                with torch.no_grad():
                    chunk = pol.eval().predict_chunk(batch)[0].numpy()
                asked[name] = {"gripper_first": round(float(chunk[0, -1]), 3),
                               "gripper_chunk_mean": round(float(chunk[:, -1].mean()), 3),
                               "dz_first": round(float(chunk[0, 2]), 3)}
            row["asked"][str(path)] = asked
        rows.append(row)
    return rows


def opens_summary(rows: list[dict]) -> dict:
    """Per policy and flows given: in how many of the asked steps the first action opens the gripper (> 0),
    by offset from the expert's nearer gripper event (grasp or release) when the expert acted."""
    out = {}
    for row in rows:
        r, g = row["offset_from_expert_release"], row["offset_from_expert_grasp"]
        key = "all" if r is None else f"release{r:+d}" if abs(r) <= abs(g) else f"grasp{g:+d}"  # the nearer event
        for path, asked in row["asked"].items():
            for name, a in asked.items():
                c = out.setdefault(path, {}).setdefault(name, {}).setdefault(key, [0, 0])
                c[0] += a["gripper_first"] > 0
                c[1] += 1
    return {p: {n: {k: f"{o}/{m}" for k, (o, m) in sorted(d.items())} for n, d in v.items()} for p, v in out.items()}


def planner_asks(rows: list[dict], groups=("third/gripper", "wrist/grid")) -> dict:
    """By offset from the expert's nearer gripper event: in how many asked steps the planner's flows are nearer
    the "release" continuation than the "hold" one, over the points the gripper decides (mean of the groups'
    distances), and the mean of those distances."""
    out = {}
    for row in rows:
        r, g = row["offset_from_expert_release"], row["offset_from_expert_grasp"]
        key = "all" if r is None else f"release{r:+d}" if abs(r) <= abs(g) else f"grasp{g:+d}"
        d = {c: float(np.mean([row["planner_vs"][c][k] for k in groups if k in row["planner_vs"][c]]))
             for c in ("release", "hold")}
        c = out.setdefault(key, {"nearer_release": 0, "asked": 0, "to_release_px": [], "to_hold_px": []})
        c["nearer_release"] += d["release"] < d["hold"]
        c["asked"] += 1
        c["to_release_px"].append(d["release"])
        c["to_hold_px"].append(d["hold"])
    return {k: {"nearer_release": f"{v['nearer_release']}/{v['asked']}",
                "to_release_px": round(float(np.mean(v["to_release_px"])), 2),
                "to_hold_px": round(float(np.mean(v["to_hold_px"])), 2), "points": list(groups)}
            for k, v in sorted(out.items())}


def release_probe(cfg: ReleaseProbeConfig) -> dict:
    if not cfg.policies or not cfg.seeds:
        raise HinflowError("give at least one policy and one seed")
    if not (cfg.steps or cfg.expert or cfg.over_bin):
        raise HinflowError("say where to ask: --steps, --expert with --around-release/--around-grasp, or --over-bin")
    if (cfg.around_grasp or cfg.around_release) and not cfg.expert:
        raise HinflowError("--around-grasp/--around-release need --expert (they are offsets from the expert's events)")
    if any(t < 0 for t in cfg.steps) or cfg.over_bin < 0:
        raise HinflowError("--steps and --over-bin must not be negative")
    check_out(cfg.out)
    policies = [load_policy(path) for path in cfg.policies]
    ck = policies[0][1]
    check_place_sphere(cfg.policies[0], ck["task"])

    def shape(c):  # what the acting policy's inputs must fit
        return c.image_size, c.frame_stack, c.flow_len

    for path, (pol, _) in zip(cfg.policies[1:], policies[1:]):
        if shape(pol.cfg) != shape(policies[0][0].cfg):
            raise HinflowError(f"{path}: another image size / frame stack / flow length than {cfg.policies[0]}")
    env = make_env(ck["task"], image_size=ck["env_image_size"])
    try:
        actor = build_actor(cfg.policies[0], cfg.planner, env, np.random.default_rng(0))
        groups, start = {}, 0
        for g in getattr(actor.samplers["third"], "groups", []):
            groups[f"third/{g.name}"] = (0, slice(start, start + g.count))
            start += g.count
        groups["wrist/grid"] = (1, slice(None))
        rows = []
        for seed in cfg.seeds:
            rows += probe_episode(env, actor, policies, seed, cfg, groups)
    finally:
        env.close()
    return write_result(cfg.out, "release_probe", {
        "policies": [str(q) for q in cfg.policies], "acting": "expert" if cfg.expert else str(cfg.policies[0]),
        "planner": str(cfg.planner) if cfg.planner else "recorded in the first policy", "seeds": list(cfg.seeds),
        "continuations": {k: list(v) for k, v in CONTINUATIONS.items()}, "opens": opens_summary(rows),
        "planner_asks": planner_asks(rows), "rows": rows})
