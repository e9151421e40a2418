"""LIBERO env speed before and after exact culling (envs/mujoco_render.py), side by side in one run on one CPU.

Per task, two envs of the same scene: `before` renders with robosuite's own full passes (exact_culling=False),
`after` is the default. Measured, alternating between the two so both see the same machine load:
- profile: ms per part of a step (physics + controller, each camera's RGB + depth pass and segmentation pass,
  the whole observation), each timed once a step over random-action steps;
- rollout: env steps/s under seeded random actions with every observation kept, as online acting steps;
- collection: the scripted expert's episodes from the same seeds in both envs (steps/s of stepping, and all-in
  with the ground-truth labelling that collection adds), with the expert's success in each;
and that the outcomes are the same: pixels that differ between the two envs' observations (RGB, depth,
segmentation, both views) and the largest difference between the GT tracks labelled from each.
Usage: python benchmarks/libero_env_throughput.py [--tasks libero/place-butter ...] [--steps 200] [--seeds 0 1000000]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from _common import RESULTS, save_json, stamp

TASKS = ["libero/place-butter", "libero/place-book", "libero/hide-chocolate", "libero/close-microwave"]


def profile(env, rng, n: int = 20) -> dict:
    """Mean ms per part of a step over n random-action steps: each part timed once a step, in order, so that what
    is cached between steps (the fixed camera's layer) is as warm as in a rollout and no warmer."""
    parts: dict = {}

    def timed(name, f):
        t0 = time.perf_counter()
        f()
        parts[name] = parts.get(name, 0.0) + 1000 * (time.perf_counter() - t0) / n

    for _ in range(n):
        action = env._osc_action(rng.uniform(-1, 1, env.action_space.shape))
        timed("physics_and_controller", lambda: env.sim.step(action))
        for view in env._cam_ids:
            timed(f"{view}_rgb_depth_pass", lambda: env._render_rgb_depth(view))
            timed(f"{view}_segmentation_pass", lambda: env._render_segmentation(view))
    for _ in range(n):
        env.sim.step(env._osc_action(rng.uniform(-1, 1, env.action_space.shape)))
        timed("observation_all_passes", env._observation)
    return parts


def triangles(env) -> dict:
    """Per camera of the `after` env, now: triangles shown in the scene, in the camera's view, and in view but not
    in its layer (what each layered pass draws)."""
    out = {}
    for view, cam in env._passes.items():
        seen = cam._shown & cam.in_view()
        row = {"scene": int(cam._faces[cam._shown].sum()), "in_view": int(cam._faces[seen].sum())}
        layer = cam._layers.get(False)
        if layer is not None:
            row["in_view_outside_layer"] = int(cam._faces[seen & ~layer.members].sum())
        out[view] = row
    return out


def _differing(a: dict, b: dict) -> dict:
    out = {}
    for key in ("rgb", "depth", "seg"):
        for view in a[key]:
            d = np.asarray(a[key][view]) != np.asarray(b[key][view])
            out[f"{key}_{view}"] = int((d.any(-1) if d.ndim == 3 else d).sum())
    return out


def _add(total: dict, part: dict) -> None:
    for k, v in part.items():
        total[k] = total.get(k, 0) + v


def rollout(envs: dict, steps: int, block: int, seed: int) -> dict:
    """Random actions, the same in both envs, in alternating blocks; every observation compared."""
    rng = np.random.default_rng(seed)
    wall = dict.fromkeys(envs, 0.0)
    cpu = dict.fromkeys(envs, 0.0)
    differing: dict = {}
    for env in envs.values():
        env.reset(seed=seed)
    done = 0
    while done < steps:
        actions = [rng.uniform(-1, 1, envs["before"].action_space.shape) for _ in range(block)]
        obs = {}
        for name, env in envs.items():
            kept = []
            w0, c0 = time.perf_counter(), time.process_time()
            for a in actions:
                o, _, _, trunc, _ = env.step(a)
                kept.append(o)
                if trunc:
                    env.reset(seed=seed + done)
            wall[name] += time.perf_counter() - w0
            cpu[name] += time.process_time() - c0
            obs[name] = kept
        for a, b in zip(obs["before"], obs["after"]):
            _add(differing, _differing(a, b))
        done += block
    return {**{f"{n}_steps_per_s": done / wall[n] for n in envs}, **{f"{n}_cpu_ms_per_step": 1000 * cpu[n] / done for n in envs},
            "speedup": wall["before"] / wall["after"], "steps_each": done, "differing_pixels": differing}


def collection(envs: dict, seeds: list[int]) -> dict:
    """The scripted expert from each seed in both envs (its own generator seeded alike), then GT labels of each."""
    from hinflow.experts import expert_episode
    from hinflow.tracking import GroundTruthTracker
    from hinflow.tracking.label import default_samplers, label_episode

    wall = dict.fromkeys(envs, 0.0)
    label = dict.fromkeys(envs, 0.0)
    steps = dict.fromkeys(envs, 0)
    success = {n: [] for n in envs}
    differing: dict = {}
    track_diff, vis_diff = 0.0, 0
    for seed in seeds:
        eps, flows = {}, {}
        for name, env in envs.items():
            t0 = time.perf_counter()
            eps[name] = ep = expert_episode(env, seed)
            wall[name] += time.perf_counter() - t0
            steps[name] += len(ep)
            success[name].append(bool(ep.succeeded))
            t0 = time.perf_counter()
            samplers = default_samplers(env.spec_, env.body_names, env.image_size)
            flows[name] = label_episode(ep.observations, samplers, GroundTruthTracker(), np.random.default_rng(seed))
            label[name] += time.perf_counter() - t0
        if len(eps["before"]) == len(eps["after"]):
            for a, b in zip(eps["before"].observations, eps["after"].observations):
                _add(differing, _differing(a, b))
            for view in flows["before"]:
                fa, fb = flows["before"][view], flows["after"][view]
                track_diff = max(track_diff, float(np.abs(fa.tracks - fb.tracks).max()))
                vis_diff += int((fa.visible != fb.visible).sum())
        else:
            differing["episode_lengths_differ"] = differing.get("episode_lengths_differ", 0) + 1
    out = {"seeds": seeds}
    for n in envs:
        out[f"{n}_expert_success"] = success[n]
        out[f"{n}_steps_per_s"] = steps[n] / wall[n]
        out[f"{n}_labelled_steps_per_s"] = steps[n] / (wall[n] + label[n])
        out[f"{n}_label_ms_per_step"] = 1000 * label[n] / steps[n]
    out.update(speedup=wall["before"] / wall["after"],
               speedup_with_labelling=(wall["before"] + label["before"]) / (wall["after"] + label["after"]),
               steps_each=steps["after"], differing_pixels=differing, gt_tracks_max_abs_diff_px=track_diff,
               gt_visibility_entries_differing=vis_diff)
    return out


def main() -> None:
    from hinflow.envs import make_env

    p = argparse.ArgumentParser()
    p.add_argument("--tasks", nargs="*", default=TASKS)
    p.add_argument("--steps", type=int, default=200, help="random-action steps per env per task")
    p.add_argument("--block", type=int, default=25)
    p.add_argument("--seeds", type=int, nargs="*", default=[0, 1_000_000],
                   help="expert episodes: a shipped init state (0-49) and a BDDL random placement")
    args = p.parse_args()
    path = RESULTS / "libero_env_throughput.json"
    per_task = {}
    for task in args.tasks:
        envs = {"before": make_env(task, exact_culling=False), "after": make_env(task)}
        rng = np.random.default_rng(0)
        for env in envs.values():
            env.reset(seed=0)
            for _ in range(5):
                env.step(rng.uniform(-1, 1, env.action_space.shape))
        row = {"static_layer_cached": {v: c.cache_static for v, c in envs["after"]._passes.items()},
               "mirror": {v: c._mirror for v, c in envs["after"]._passes.items()},
               "profile_ms": {n: profile(env, np.random.default_rng(1)) for n, env in envs.items()},
               "rollout": rollout(envs, args.steps, args.block, seed=2)}
        row["triangles_after_rollout"] = triangles(envs["after"])
        row["collection"] = collection(envs, args.seeds)
        row["after_passes"] = {v: dict(c.stats) for v, c in envs["after"]._passes.items()}
        for env in envs.values():
            env.close()
        per_task[task] = row
        print(task, f"rollout x{row['rollout']['speedup']:.2f}", f"collection x{row['collection']['speedup']:.2f}",
              row["rollout"]["differing_pixels"], flush=True)
    save_json(path, {
        **stamp(),
        "note": ("one process, both 128x128 cameras with RGB + depth + segmentation every step; before = robosuite's "
                 "full passes, after = exact frustum culling + the fixed camera's cached layer of geoms welded to the "
                 "world or at rest; the two envs alternate in blocks (rollout) or episodes (collection) on the same "
                 "machine; after_passes counts the after env's passes composited over the layer or drawn in full"),
        "summary": {t: {"rollout_speedup": r["rollout"]["speedup"], "collection_speedup": r["collection"]["speedup"],
                        "collection_speedup_with_labelling": r["collection"]["speedup_with_labelling"],
                        "after_rollout_steps_per_s": r["rollout"]["after_steps_per_s"],
                        "before_rollout_steps_per_s": r["rollout"]["before_steps_per_s"]} for t, r in per_task.items()},
        "per_task": per_task,
    })
    print("wrote", path)


if __name__ == "__main__":
    main()
