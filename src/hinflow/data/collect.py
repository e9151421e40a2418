"""Collect action-free videos or action-labelled demos with the scripted experts, labelled with GT flows.

Every finished episode is written atomically as its own file; a manifest (collection.json) records how many
expert attempts were made, so `resume=True` continues with fresh seeds exactly where a killed run stopped.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hinflow.data.hdf5 import TMP_SUFFIX, EpisodeData, ViewData, episode_files, open_episode, write_episode
from hinflow.envs import make_env
from hinflow.envs.rollout import run_episode
from hinflow.errors import HinflowError
from hinflow.experts import make_expert
from hinflow.runlog import provenance
from hinflow.tasks import check_same_task, get_task, recorded_task, task_embedding, task_index
from hinflow.tracking import GroundTruthTracker
from hinflow.tracking.label import FLOW_HORIZON, default_samplers, label_episode
from hinflow.workers import InOrder, SpawnPool

# Environment seeds per dataset kind are disjoint from each other and from evaluation seeds (0, 1, 2, ...).
DEFAULT_BASE_SEED = {"videos": 1_000_000, "demos": 2_000_000}
SETTLE_STEPS = 10  # steps recorded after the expert finishes, so data also shows holding still
MANIFEST = "collection.json"


def episode_data(ep, spec, body_names, flows, kind: str, image_size: int) -> EpisodeData:
    """Turn a recorded rollout and its flow labels into the on-disk record (pixels -> [0, 1])."""
    T = len(ep)
    obs = ep.observations[:T]
    views = {}
    for view, fl in flows.items():
        views[view] = ViewData(
            video=np.stack([o["rgb"][view] for o in obs]),
            points=fl.points[:T] / image_size,
            tracks=fl.tracks[:T] / image_size,
            vis=fl.visible[:T],
            past=fl.past[:T] / image_size,
            past_vis=fl.past_visible[:T],
            point_sets=fl.sets,
            seg=np.stack([o["seg"][view] for o in obs]).astype(np.uint8) if view == "third" else None,
        )
    return EpisodeData(
        task=spec.name, env_id=spec.env_id, kind=kind, seed=int(ep.seed), proprio=np.stack([o["proprio"] for o in obs]),
        success=np.asarray(ep.success, bool), views=views,
        actions=np.stack(ep.actions) if kind != "videos" else None,
        task_id=task_index(spec.name), task_emb=task_embedding(spec.name),
        point_groups=[[b.name, b.count] for b in spec.bodies], body_names=list(body_names), flow_horizon=FLOW_HORIZON,
        robot_qpos=np.stack([o["qpos"] for o in obs]) if "qpos" in obs[0] else None,
    )


def _write_manifest(out: Path, manifest: dict) -> None:
    tmp = out / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=2) + "\n")
    os.replace(tmp, out / MANIFEST)


def _attempt(env, spec, kind: str, ep_seed: int, image_size: int, action_noise: float, keep_failures: bool,
             point_sets: int = 1, fixed_timing: bool = False, kicks: tuple[float, float] = (0.0, 0.0)):
    """One expert episode from env seed `ep_seed` -> (succeeded, its on-disk record or None). Everything random in it
    draws from a generator seeded by `ep_seed`, so the result does not depend on which process ran it.
    `kicks` (chance per step, size): before the expert first closes the gripper, a step may be knocked off course by
    N(0, size) on each translation action; the expert then recovers from where it was knocked to (collect)."""
    rng = np.random.default_rng(ep_seed)
    holder = {"done_for": 0, "grasped": False}
    kick_prob, kick_size = kicks

    def on_reset(_obs):
        holder["expert"] = make_expert(spec.name, env, rng, diverse=(kind == "videos"), fixed_timing=fixed_timing)

    def act(_obs):
        a = holder["expert"].act()
        if action_noise > 0:
            a[:3] = np.clip(a[:3] + rng.normal(0, action_noise, 3), -1, 1)
        holder["grasped"] |= bool(a[-1] < 0)  # the gripper closes: from here a kick could knock the object away
        if kick_prob > 0 and not holder["grasped"] and rng.random() < kick_prob:
            a[:3] = np.clip(a[:3] + rng.normal(0, kick_size, 3), -1, 1)
        return a

    def stop(_ep):
        holder["done_for"] += holder["expert"].done
        return holder["done_for"] > SETTLE_STEPS

    ep = run_episode(env, act, ep_seed, on_reset=on_reset, stop_when=stop)
    if not (ep.succeeded or keep_failures):
        return ep.succeeded, None
    flows = label_episode(ep.observations, default_samplers(spec, env.body_names, image_size), GroundTruthTracker(), rng,
                          sets=point_sets)
    return ep.succeeded, episode_data(ep, spec, env.body_names, flows, kind, image_size)


def _worker_env(task: str, image_size: int):
    return make_env(task, image_size=image_size)


def _worker_attempt(env, task: str, *args):
    return _attempt(env, get_task(task), *args)


class _Attempts:
    """Expert attempts for seeds base, base+1, ... returned strictly in seed order. With workers > 1 they run in
    spawned processes (each with its own env), `workers + 1` seeds ahead of the one being written."""

    def __init__(self, spec, kind, image_size, action_noise, keep_failures, point_sets, fixed_timing, kicks,
                 workers: int):
        self.spec, self.workers = spec, workers
        self.args = (kind, image_size, action_noise, keep_failures, point_sets, fixed_timing, kicks)
        if workers > 1:
            self.pool = SpawnPool(workers, _worker_env, spec.name, image_size)
            self.queue = InOrder(self.pool, workers + 1, "seed")
        else:
            self.env = make_env(spec.name, image_size=image_size)

    def run(self, ep_seed: int):
        kind, *rest = self.args
        if self.workers <= 1:
            return _attempt(self.env, self.spec, kind, ep_seed, *rest)
        return self.queue.next(ep_seed, lambda seed: (_worker_attempt, self.spec.name, kind, seed, *rest))

    def close(self) -> None:
        if self.workers > 1:  # attempts still in flight are dropped: a resumed collection redoes them
            self.pool.close()
        else:
            self.env.close()


def check_point_sets(folder: Path, kind: str, point_sets: int) -> None:
    """Refuse to add to (or reuse) a collection labelled with another number of query-point sets per step: the
    policy dataset would weigh its steps unevenly, and relabelling needs the simulator."""
    manifest = Path(folder) / MANIFEST
    stored = json.loads(manifest.read_text()).get("point_sets", 1) if manifest.exists() else point_sets
    if stored != point_sets:
        raise HinflowError(f"{folder} holds {kind} with {stored} query-point sets per step, not {point_sets}: pass "
                           f"--point-sets {stored}, or collect them anew into another folder")


def folder_task(folder: Path) -> str | None:
    """The task (variant) a collection folder holds, from its manifest or else its first episode; None if empty."""
    folder = Path(folder)
    manifest = folder / MANIFEST
    if manifest.exists():
        m = json.loads(manifest.read_text())
        return recorded_task(m["task"], m.get("env_id"), str(manifest))
    files = episode_files(folder) if folder.is_dir() else []
    if not files:
        return None
    with open_episode(files[0]) as f:
        a = f["root"].attrs
        return recorded_task(str(a["task"]), str(a["env_id"]) if "env_id" in a else None, str(files[0]))


def check_task_variant(folder: Path, task: str) -> None:
    """Refuse to add to (or reuse) a collection of another task or task variant (a dataset of the stock
    PlaceSphere-v1 is not one of the paper's PlaceSphere-v2, though both were once called place-sphere)."""
    found = folder_task(folder)
    if found is not None:
        check_same_task(found, get_task(task).name, str(folder))


def collect(task: str, episodes: int, kind: str, out: str | Path, seed: int | None = None, resume: bool = False,
            image_size: int = 128, action_noise: float = 0.0, keep_failures: bool = False,
            progress: bool = True, workers: int = 1, point_sets: int = 1, fixed_timing: bool = True,
            kick_prob: float = 0.0, kick_noise: float = 0.3) -> dict:
    """`point_sets` > 1 labels every step with that many independent draws of query points (label_clip).
    `kick_prob` (videos): the chance that a step before the first grasp is knocked off course by N(0, kick_noise)
    on each translation action; the expert recovers from there, so the videos also show its way back from states
    off its own path (where a policy's drift takes it), while every unkicked step is the expert's own.
    `fixed_timing` (videos): the randomised expert's paths without its random speed scale and pauses; False adds
    them (a one-frame planner then cannot tell when the gripper will act: the planner experiment of 2026-12-15).
    `workers` > 1 runs the expert in that many processes. The seeds, their order and the manifest are the same
    as with one; the episodes too, up to simulator noise (an env's state after earlier episodes shifts PhysX's
    poses by ~1e-5 m, so the same seed can differ in a few edge pixels between two env instances)."""
    if kind not in DEFAULT_BASE_SEED:
        raise HinflowError(f"unknown --kind {kind!r}; valid kinds: videos, demos")
    if kind == "demos" and kick_prob > 0:  # a demo's actions are what the policy imitates
        raise HinflowError("--kick-prob is for videos: demos with kicks would teach the policy to be knocked off course")
    spec = get_task(task)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob("*" + TMP_SUFFIX):  # an episode that was being written when a run was killed
        stale.unlink()
    existing = episode_files(out)
    manifest_path = out / MANIFEST
    if existing and not resume:
        raise HinflowError(f"{out} already holds {len(existing)} episodes; pass --resume to continue it, or choose another --out")
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    if manifest and manifest.get("kind") != kind:
        raise HinflowError(f"{out} holds {manifest.get('kind')} of {manifest.get('task')}, not {kind} of {spec.name}")
    check_task_variant(out, spec.name)
    check_point_sets(out, kind, point_sets)
    seeds = []
    for p in existing:  # a damaged final-named file cannot come from our atomic writer: stop and say so
        with open_episode(p) as f:
            seeds.append(int(f["root"].attrs["seed"]))
            held = int(f["root"].attrs["image_size"])
        if held != image_size:  # one dataset, one resolution
            raise HinflowError(f"{out} holds {held} px episodes ({p.name}); resume it with --image-size {held}, or "
                               f"collect {image_size} px into another --out")
    if kind == "videos" and manifest:  # video sets from before the option have the random timing
        manifest.setdefault("fixed_timing", False)
    if manifest:  # sets from before kicks had none
        manifest.setdefault("kick_prob", 0.0)
        manifest.setdefault("kick_noise", 0.0)
    kick_noise = kick_noise if kick_prob > 0 else 0.0  # no kicks: their size means nothing
    for key, value in (("action_noise", action_noise), ("keep_failures", keep_failures), ("fixed_timing", fixed_timing),
                       ("kick_prob", kick_prob), ("kick_noise", kick_noise)):
        if key in manifest and manifest[key] != value:
            raise HinflowError(f"{out} was collected with --{key.replace('_', '-')} {manifest[key]}, not {value}: "
                               f"resume it with the same, or collect into another --out")
    base = manifest.get("base_seed", DEFAULT_BASE_SEED[kind] if seed is None else seed)
    # A kill between an episode's rename and the manifest update leaves the manifest one attempt behind.
    attempts = max([manifest.get("attempts", 0)] + [s - base + 1 for s in seeds])
    made_by = manifest.get("made_by", [])  # each command that added episodes, with its git SHA
    manifest = {"task": spec.name, "env_id": spec.env_id, "kind": kind, "base_seed": base,
                "attempts": attempts, "successes": max(manifest.get("successes", 0), len(existing)),
                "written": len(existing),
                "image_size": image_size, "action_noise": action_noise, "keep_failures": keep_failures,
                "point_sets": point_sets, **({"fixed_timing": fixed_timing} if kind == "videos" else {}),
                "kick_prob": kick_prob, "kick_noise": kick_noise}
    manifest["expert_success_rate"] = manifest["successes"] / manifest["attempts"] if manifest["attempts"] else 0.0

    written = len(existing)
    if written >= episodes:
        return manifest
    manifest["made_by"] = made_by + [provenance()]
    attempts_runner = _Attempts(spec, kind, image_size, action_noise, keep_failures, point_sets, fixed_timing,
                                (kick_prob, kick_noise), workers)
    bar = tqdm(total=episodes, initial=written, desc=f"collect {kind} {spec.name}", unit="ep", disable=not progress)
    try:
        while written < episodes:
            succeeded, data = attempts_runner.run(manifest["base_seed"] + manifest["attempts"])
            manifest["attempts"] += 1
            manifest["successes"] += succeeded
            if data is not None:
                write_episode(out / f"episode_{written:05d}.h5", data)
                written += 1
                bar.update(1)
            manifest["written"] = written
            manifest["expert_success_rate"] = manifest["successes"] / manifest["attempts"]
            _write_manifest(out, manifest)
    finally:
        bar.close()
        attempts_runner.close()
    return manifest
