"""First frames of each ManiSkill task, stock (-v1) beside the paper variant, both cameras at 128 px.

Writes docs/images/tasks/<task>.png: stock third | stock wrist | paper third | paper wrist (reset seed 0).
Usage: python scripts/task_frames.py [--seed 0] [--out docs/images/tasks]
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

TASKS = ("place-sphere", "pull-cube-tool", "poke-cube")


def frames(task: str, seed: int) -> list[np.ndarray]:
    from hinflow.envs import make_env

    env = make_env(task, image_size=128)
    try:
        obs, _ = env.reset(seed=seed)
    finally:
        env.close()
    return [obs["rgb"]["third"], obs["rgb"]["wrist"]]


def labelled(img: np.ndarray, text: str) -> np.ndarray:
    import cv2

    head = np.full((18, img.shape[1], 3), 255, np.uint8)
    cv2.putText(head, text, (3, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([head, img], 0)


def main() -> None:
    import imageio.v3 as iio

    p = argparse.ArgumentParser()
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, default=Path("docs/images/tasks"))
    args = p.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for short in TASKS:
        stock = frames(f"maniskill/{short}-v1", args.seed)
        paper = frames(f"maniskill/{short}", args.seed)
        tiles = [labelled(stock[0], "v1 third"), labelled(stock[1], "v1 wrist"),
                 labelled(paper[0], "paper third"), labelled(paper[1], "paper wrist")]
        gap = np.full((tiles[0].shape[0], 4, 3), 255, np.uint8)
        row = np.concatenate([t for tile in tiles for t in (tile, gap)][:-1], 1)
        iio.imwrite(args.out / f"{short}.png", row)
        print(args.out / f"{short}.png")


if __name__ == "__main__":
    main()
