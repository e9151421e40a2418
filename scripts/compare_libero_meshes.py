"""Side-by-side renders of LIBERO scenes with the original and the decimated visual meshes (same init state).

Writes docs/images/libero_meshes_compare.jpg (rows: tasks; columns: original third | decimated third |
original wrist | decimated wrist | 4x |difference| of the third view), prints the mean absolute pixel
difference per view, the triangle counts and the CPU time of one observation (both cameras, depth, segmentation).
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from hinflow.envs import make_env
from hinflow.viz import label

TASKS = ["libero/place-butter", "libero/place-book", "libero/hide-chocolate", "libero/close-microwave"]


def render(task: str, mesh_keep):
    env = make_env(task, mesh_keep=mesh_keep)
    obs, _ = env.reset(seed=0)
    c0 = time.process_time()
    for _ in range(10):
        env._observation()
    cpu_ms = (time.process_time() - c0) / 10 * 1000
    faces = int(env._sim.model.mesh_facenum.sum())
    env.close()
    return obs["rgb"], faces, cpu_ms


def main(out: str = "docs/images/libero_meshes_compare.jpg") -> None:
    rows = []
    for task in TASKS:
        (orig, f0, ms0), (light, f1, ms1) = render(task, None), render(task, 0.25)
        diffs = {v: np.abs(orig[v].astype(int) - light[v].astype(int)).mean() for v in ("third", "wrist")}
        print(f"{task}: triangles {f0} -> {f1}; observation {ms0:.0f} -> {ms1:.0f} CPU ms; mean |difference| "
              f"third {diffs['third']:.2f}, wrist {diffs['wrist']:.2f} / 255")
        big = lambda im, txt: label(np.kron(im, np.ones((2, 2, 1), np.uint8)), txt)  # noqa: E731
        d = np.clip(4 * np.abs(orig["third"].astype(int) - light["third"].astype(int)), 0, 255).astype(np.uint8)
        rows.append(np.concatenate([big(orig["third"], "original"), big(light["third"], "decimated"),
                                    big(orig["wrist"], "original wrist"), big(light["wrist"], "decimated wrist"),
                                    big(d, "4x |diff|")], 1))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(out, np.concatenate(rows, 0), quality=85)
    print("wrote", out)


if __name__ == "__main__":
    main(*sys.argv[1:])
