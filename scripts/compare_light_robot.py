"""Side-by-side renders of the stock and the light robot meshes: same seed, same actions, both cameras.

Writes docs/images/light_robot_compare.png (rows: tasks; columns: stock third | light third | stock wrist |
light wrist) and prints the mean absolute pixel difference per view.
"""
from __future__ import annotations

import sys
from pathlib import Path

import imageio.v2 as imageio
import numpy as np

from hinflow.envs import make_env
from hinflow.envs.light_panda import register_light_panda  # noqa: F401  (import check)
from hinflow.viz import label

TASKS = ["maniskill/place-sphere", "maniskill/pull-cube-tool", "maniskill/poke-cube"]


def frames_after(task: str, light: bool, actions: np.ndarray) -> dict:
    env = make_env(task, light_robot=light)
    obs, _ = env.reset(seed=1)
    for a in actions:
        obs, *_ = env.step(a)
    env.close()
    return obs["rgb"]


def main(out: str = "docs/images/light_robot_compare.png") -> None:
    actions = np.tile(np.array([[0.3, 0.2, -0.4, 1.0]], np.float32), (8, 1))
    rows = []
    for task in TASKS:
        stock, light = frames_after(task, False, actions), frames_after(task, True, actions)
        for view in ("third", "wrist"):
            diff = np.abs(stock[view].astype(int) - light[view].astype(int)).mean()
            print(f"{task} {view}: mean |stock - light| = {diff:.2f} / 255")
        big = lambda im, txt: label(np.kron(im, np.ones((2, 2, 1), np.uint8)), txt)  # noqa: E731
        rows.append(np.concatenate([big(stock["third"], "stock"), big(light["third"], "light"),
                                    big(stock["wrist"], "stock wrist"), big(light["wrist"], "light wrist")], 1))
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(out, np.concatenate(rows, 0))
    print("wrote", out)


if __name__ == "__main__":
    main(*sys.argv[1:])
