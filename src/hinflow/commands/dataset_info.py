"""dataset-info: what a dataset folder holds, and a flow-overlay PNG of one of its episodes."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

from hinflow.options import MaybePath


@dataclass
class DatasetInfo:
    """Print episodes, steps and success rate of a dataset folder; draw the flows of a random episode."""

    path: tyro.conf.Positional[Path]  # a dataset folder (of episode files)
    out: MaybePath = None  # PNG path; default runs/dataset-info/<folder>_<episode>.png (never inside the data)
    seed: int = 0  # picks the episode drawn

    def run(self) -> None:
        import numpy as np

        from hinflow.data.hdf5 import episode_files, open_episode, read_episode
        from hinflow.viz import side_by_side_overlays, write_strip

        files = episode_files(self.path)
        if not files:
            from hinflow.errors import HinflowError

            raise HinflowError(f"{self.path}: no episode files (*.h5)")
        from hinflow.tasks import TASKS, recorded_task

        steps, succ, recorded, kinds, tasks = 0, 0, 0, set(), set()
        size = 0
        for p in files:
            with open_episode(p) as f:
                a = f["root"].attrs
                steps += int(a["num_steps"])
                if a.get("success_recorded", True):
                    recorded += 1
                    succ += bool(a.get("success", False))
                kinds.add(str(a["kind"]))
                task = recorded_task(str(a["task"]), str(a["env_id"]) if "env_id" in a else None, str(p))
                tasks.add(f"{task} ({TASKS[task].env_id})" if task in TASKS else task)
            size += p.stat().st_size
        print(f"{self.path}: {len(files)} episodes, {steps} steps ({steps / len(files):.1f} per episode), "
              f"kind {'/'.join(sorted(kinds))}, task {'/'.join(sorted(tasks))}")
        rate = f"{succ}/{recorded} = {succ / recorded:.1%}" if recorded else "not recorded"
        if 0 < recorded < len(files):
            rate += f" ({len(files) - recorded} episodes without a record)"
        print(f"success (evaluation only): {rate}; size on disk {size / 2**20:.1f} MiB")
        pick = files[np.random.default_rng(self.seed).integers(len(files))]
        ep = read_episode(pick)
        views = {view: (v.video, v.tracks[:, :, v.point_set(0)] * v.video.shape[1], v.vis[:, :, v.point_set(0)],
                        [c for _, c in ep.point_groups] if view == "third" else [v.points.shape[1]])
                 for view, v in ep.views.items()}  # of several query-point sets per step, the first
        frames = side_by_side_overlays(views, every=ep.flow_horizon)
        out = self.out or Path("runs") / "dataset-info" / f"{Path(self.path).resolve().name}_{pick.stem}.png"
        write_strip(out, frames)
        print(f"flows of {pick.name}: {out}")
