"""What a live ManiSkill env actually does, measured rather than read from the task registry: object ranges
over many resets, the third-person camera's pose recovered from its extrinsics, the horizon and the proprio.
Used by benchmarks/task_variants.py and the task tests to check the registry against the simulator."""
from __future__ import annotations

import numpy as np

from hinflow.envs import make_env
from hinflow.tasks import get_task


def camera_pose_from_extrinsic(E: np.ndarray, target_hint=None) -> dict:
    """Eye (camera centre) and viewing direction of an OpenCV world->camera [R | t]. A look-at target is any
    point on the optical axis: given `target_hint` (the registry's), the point of the axis at the hint's
    distance is returned with the hint's distance from the axis (0 when the camera looks at it)."""
    R, t = np.asarray(E, np.float64)[:3, :3], np.asarray(E, np.float64)[:3, 3]
    eye = -R.T @ t
    forward = R[2]  # OpenCV: +z looks into the scene
    out = {"eye": eye.round(4).tolist(), "forward": forward.round(4).tolist()}
    if target_hint is not None:
        hint = np.asarray(target_hint, np.float64)
        d = float(np.dot(hint - eye, forward))
        out["target"] = (eye + d * forward).round(4).tolist()
        out["target_off_axis_m"] = round(float(np.linalg.norm(hint - (eye + d * forward))), 6)
    return out


def measure_task(task: str, resets: int = 200, seed0: int = 0) -> dict:
    """Reset a task's env `resets` times (seeds seed0..) and report what it did."""
    spec = get_task(task)
    env = make_env(spec.name)
    bodies = [b for b, _ in spec.layout] + [b for b in ("goal_region",) if b in env.body_names]
    ids = {b: env.body_names.index(b) for b in bodies}
    xy = {b: [] for b in bodies}
    try:
        for s in range(seed0, seed0 + resets):
            obs, _ = env.reset(seed=s)
            for b, i in ids.items():
                xy[b].append(obs["body_poses"][i][:2, 3])
        cam = camera_pose_from_extrinsic(obs["cams"]["third"]["E"],
                                         spec.third_camera_pose[1] if spec.third_camera_pose else None)
        proprio_dim = int(obs["proprio"].shape[0])
    finally:
        env.close()
    objects = {}
    for b, pts in xy.items():
        p = np.asarray(pts, np.float64)
        objects[b] = {"x": [round(float(p[:, 0].min()), 4), round(float(p[:, 0].max()), 4)],
                      "y": [round(float(p[:, 1].min()), 4), round(float(p[:, 1].max()), 4)]}
    return {"env_id": spec.env_id, "resets": resets, "seeds": f"{seed0}..{seed0 + resets - 1}", "objects": objects,
            "third_camera": cam, "horizon": spec.horizon, "proprio": list(spec.proprio), "proprio_dim": proprio_dim}
