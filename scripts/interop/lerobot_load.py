"""Load a `hinflow export --format lerobot` folder with LeRobot's own `LeRobotDataset` and compare it with the
episodes it came from: every feature at every index, the frames at a spread of indices. Prints one JSON object.

    PYTHONPATH=.venv/interop python scripts/interop/lerobot_load.py --dataset LR --episodes DEMOS
"""
import _real_readers  # noqa: F401  (first: makes torchvision importable)

import argparse
import importlib.metadata as md
import json

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from hinflow.data.hdf5 import episode_files, read_episode

VIEWS = ("third", "wrist")
FLOW_KEYS = ("points", "tracks", "vis", "past", "past_vis", "seg")


def expected(episodes) -> dict[str, np.ndarray]:
    """Our episodes as LeRobot's frame table should hold them: one row per step, episodes one after another."""
    cols: dict[str, list] = {}
    for ep in episodes:
        cols.setdefault("observation.state", []).append(ep.proprio)
        if ep.actions is not None:
            cols.setdefault("action", []).append(ep.actions)
        if ep.robot_qpos is not None:
            cols.setdefault("hinflow.robot_qpos", []).append(ep.robot_qpos)
        for view in VIEWS:
            for key in FLOW_KEYS:
                value = getattr(ep.views[view], key)
                if value is not None:
                    cols.setdefault(f"hinflow.{view}.{key}", []).append(value)
    return {k: np.concatenate(v) for k, v in cols.items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--dataset", required=True)
    ap.add_argument("--episodes", required=True)
    ap.add_argument("--video-indices", type=int, default=12, help="indices whose frames are decoded and compared")
    args = ap.parse_args()
    episodes = [read_episode(p) for p in episode_files(args.episodes)]
    want = expected(episodes)
    ds = LeRobotDataset("local/hinflow-export", root=args.dataset, video_backend="pyav")
    hf = ds.hf_dataset.with_format("numpy")  # the table every __getitem__ reads its non-video features from
    mismatches = {}
    for key, arr in want.items():
        got = np.stack(hf[key]) if len(arr) else arr
        mismatches[key] = int(len(arr)) if got.shape != arr.shape else int(
            (got.reshape(len(arr), -1) != arr.reshape(len(arr), -1).astype(got.dtype)).any(1).sum())
    starts = np.cumsum([0] + [ep.num_steps for ep in episodes])
    frames = np.concatenate([np.stack([ep.views[v].video for v in VIEWS], 1) for ep in episodes])  # (N, 2, H, W, 3)
    indices = sorted({int(i) for i in np.linspace(0, len(ds) - 1, args.video_indices)} | {int(s) for s in starts[:-1]})
    errors, item_mismatch = [], 0
    for i in indices:
        item = ds[i]
        for k, view in enumerate(VIEWS):
            img = item[f"observation.images.{view}"].numpy()  # (3, H, W) in [0, 1]
            errors.append(np.abs(img.transpose(1, 2, 0) * 255.0 - frames[i, k].astype(np.float64)))
        e = int(np.searchsorted(starts, i, side="right") - 1)
        item_mismatch += int(item["episode_index"]) != e or int(item["frame_index"]) != i - starts[e] \
            or item["task"] != episodes[e].task \
            or not np.array_equal(item["observation.state"].numpy(), want["observation.state"][i])
    err = np.concatenate([x.reshape(-1) for x in errors])
    print(json.dumps({
        "reader": "lerobot.datasets.lerobot_dataset.LeRobotDataset", "video_backend": "pyav",
        "packages": {p: md.version(p) for p in ("lerobot", "datasets", "torchvision", "av", "pyarrow", "torch")},
        "frames": len(ds), "episodes": ds.num_episodes, "expected_frames": int(starts[-1]),
        "expected_episodes": len(episodes), "features_compared": sorted(want), "mismatched_rows": mismatches,
        "video_indices": indices, "item_mismatches": item_mismatch,
        "video_abs_err_mean": float(err.mean()), "video_abs_err_max": float(err.max())}))


if __name__ == "__main__":
    main()
