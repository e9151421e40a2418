"""Our exports in the real readers, and a real writer's dataset in ours, on freshly collected PlaceSphere demos:
  1. `hinflow export --format lerobot` loaded by LeRobot's own LeRobotDataset (every feature at every index,
     frames at a spread of indices);
  2. a dataset written by LeRobot's own writer (AV1, 4:2:0) imported, then `dataset-info`, `train-planner`,
     `pretrain` and both exports run on it;
  3. `hinflow export --format atm` walked index by index by ATM's reading rules (scripts/interop/atm_rules.py)
     and, given a checkout of ATM (`--atm PATH`; ATM is not on the package index), by ATM's own
     ATMPretrainDataset and BCDataset with its configs' settings (scripts/interop/atm_load.py).
Needs the real readers: `make interop`; with --atm also what ATM's dataloaders import, beside them:
`.venv/bin/pip install --no-deps --target .venv/interop robomimic==0.3.0 natsort==8.4.0`.
Usage: python benchmarks/interop.py [--episodes 3] [--atm PATH] -> benchmarks/results/interop.json
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from _common import REPO, write

sys.path.insert(0, str(REPO / "scripts" / "interop"))
from atm_rules import atm_walk  # noqa: E402
from real import run_real  # noqa: E402

HINFLOW = [sys.executable, "-m", "hinflow.cli"]
TINY = {"train-planner": ["--steps", "2", "--batch-size", "4", "--image-size", "32", "--patch-size", "16", "--dim", "32",
                          "--depth", "1", "--heads", "2", "--threads", "1"],
        "pretrain": ["--steps", "2", "--batch-size", "4", "--threads", "1", "--precision", "fp32", "--image-size", "32",
                     "--dim", "32", "--spatial-depth", "1", "--temporal-depth", "1", "--heads", "2", "--head-hidden",
                     "64", "--conv-channels", "8"]}


def cli(*args) -> dict:
    t = time.perf_counter()
    r = subprocess.run([*HINFLOW, *map(str, args)], capture_output=True, text=True)
    return {"command": "hinflow " + " ".join(map(str, args[:1])), "returncode": r.returncode,
            "seconds": round(time.perf_counter() - t, 1), "error": r.stderr.strip().splitlines()[-1] if r.returncode else None}


def main() -> None:
    import h5py

    from hinflow.data.atm import export_atm
    from hinflow.data.collect import collect
    from hinflow.data.hdf5 import episode_files, read_episode
    from hinflow.data.lerobot import export_lerobot

    p = argparse.ArgumentParser()
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--task", default="maniskill/place-sphere")
    p.add_argument("--atm", type=Path, default=None, help="a checkout of Large-Trajectory-Model/ATM")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="interop-") as tmp:
        tmp = Path(tmp)
        demos = tmp / "demos"
        collect(args.task, args.episodes, "demos", demos, progress=False)
        export_lerobot(demos, tmp / "lr", progress=False)
        lerobot_load = run_real("lerobot_load.py", "--dataset", tmp / "lr", "--episodes", demos)

        written = run_real("lerobot_write.py", "--episodes", demos, "--out", tmp / "rec")
        data = tmp / "imported"
        commands = [cli("import", tmp / "rec", "--format", "lerobot", "--out", data, "--task", "real/lerobot-sphere",
                        "--no-progress")]
        frame_err = None
        if commands[0]["returncode"] == 0:
            ours, eps = [read_episode(f) for f in episode_files(demos)], [read_episode(f) for f in episode_files(data)]
            frame_err = {view: float(np.mean([np.abs(a.views[view].video.astype(int) - b.views[view].video.astype(int)).mean()
                                              for a, b in zip(ours, eps)])) for view in ("third", "wrist")}
            commands += [cli("dataset-info", data, "--out", tmp / "info.png"),
                         cli("train-planner", "--data", data, "--out", tmp / "planner", "--no-progress", *TINY["train-planner"]),
                         cli("pretrain", "--demos", data, "--out", tmp / "policy", "--no-progress", *TINY["pretrain"]),
                         cli("export", data, "--format", "atm", "--out", tmp / "atm-of-imported", "--no-progress"),
                         cli("export", data, "--format", "lerobot", "--out", tmp / "lr-of-imported", "--no-progress")]

        t = time.perf_counter()
        export_atm(demos, tmp / "atm", val_fraction=0.0, progress=False)
        export_s = time.perf_counter() - t
        walk = atm_walk(tmp / "atm" / "train", extra_state_keys=("joint_states", "gripper_states"))
        atm_own = (run_real("atm_load.py", "--folder", tmp / "atm" / "train", path=(args.atm.resolve(),))
                   if args.atm else {"skipped": "no --atm checkout given"})
        tracks = {}
        for f in sorted((tmp / "atm").glob("demo_*.hdf5")):
            with h5py.File(f) as h:
                for view in ("agentview", "eye_in_hand"):
                    vis = h[f"root/{view}/vis"][0]
                    tracks.setdefault(view, []).append({"tracks": int(vis.shape[1]), "min_visible_at_a_step": int(vis.sum(1).min())})
    write("interop", {
        "task": args.task, "episodes": args.episodes,
        "lerobot_load": lerobot_load,
        "lerobot_writer_import": {"written": written, "frames_abs_err_mean_vs_original": frame_err, "commands": commands},
        "atm_walk": {"rules": "scripts/interop/atm_rules.py (ATM b1f2117: ATMPretrainDataset with "
                              "sample_tracks_visible_first, BCDataset with extra_states joint_states, gripper_states)",
                     "export_s": round(export_s, 1), **walk, "raised": walk["raised"][:10], "raised_count": len(walk["raised"]),
                     "per_file": tracks},
        "atm_own_datasets": atm_own})


if __name__ == "__main__":
    main()
