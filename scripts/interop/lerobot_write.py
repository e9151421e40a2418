"""Write a LeRobot dataset with LeRobot's own writer (`LeRobotDataset.create`, `add_frame`, `save_episode`,
`finalize`: AV1 video in 4:2:0, LeRobot's defaults) from the frames, state and actions of our episodes, the way
a LeRobot user's recording arrives. Prints one JSON object.

    PYTHONPATH=.venv/interop python scripts/interop/lerobot_write.py --episodes DEMOS --out LR
"""
import _real_readers  # noqa: F401  (first: makes torchvision importable)

import argparse
import importlib.metadata as md
import json

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from hinflow.data.hdf5 import episode_files, read_episode

CAMERAS = {"third": "observation.images.front", "wrist": "observation.images.wrist"}  # LeRobot-style camera names


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--fps", type=int, default=20)
    args = ap.parse_args()
    episodes = [read_episode(p) for p in episode_files(args.episodes)]
    first = episodes[0]
    size = first.image_size
    features = {cam: {"dtype": "video", "shape": (size, size, 3), "names": ["height", "width", "channels"]}
                for cam in CAMERAS.values()}
    features["observation.state"] = {"dtype": "float32", "shape": (first.proprio.shape[1],), "names": None}
    features["action"] = {"dtype": "float32", "shape": (first.actions.shape[1],), "names": None}
    ds = LeRobotDataset.create("local/recorded", fps=args.fps, features=features, root=args.out, robot_type="panda",
                               use_videos=True, image_writer_threads=0)
    for ep in episodes:
        for t in range(ep.num_steps):
            frame = {cam: ep.views[view].video[t] for view, cam in CAMERAS.items()}
            frame.update({"observation.state": ep.proprio[t].astype(np.float32),
                          "action": ep.actions[t].astype(np.float32), "task": "pick up the sphere and place it"})
            ds.add_frame(frame)
        ds.save_episode()
    ds.finalize()
    info = json.loads((ds.root / "meta" / "info.json").read_text())
    print(json.dumps({"writer": "lerobot.datasets.lerobot_dataset.LeRobotDataset.create",
                      "packages": {p: md.version(p) for p in ("lerobot", "datasets", "av")},
                      "episodes": info["total_episodes"], "frames": info["total_frames"], "cameras": list(CAMERAS.values()),
                      "video": {cam: {k: info["features"][cam]["info"][k] for k in ("video.codec", "video.pix_fmt")}
                                for cam in CAMERAS.values()}}))


if __name__ == "__main__":
    main()
