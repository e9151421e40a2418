"""import-videos: a folder of your own episodes (videos, optional actions and masks) -> HDF5 with flow labels."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import tyro

from hinflow.tracking.factory import TrackerName


@dataclass
class ImportVideos:
    """Import episodes recorded outside simulation; flows come from a video tracker. The folder layout is in
    docs/data_format.md ("Importing your own videos")."""

    src: tyro.conf.Positional[Path]  # one sub-folder per episode
    out: Path  # new dataset folder (must not exist)
    task: str = "real/my-task"  # a registered task lends its point counts; any other name starts a new task
    views: tuple[str, ...] = ("third", "wrist")
    tracker: TrackerName = "lk"
    tracker_checkpoint: Path | None = None  # CoTracker3 checkpoint file for --tracker cotracker
    image_size: int = 128
    points_per_object: int | None = None  # default: the task's counts, else 10
    seed: int = 0

    def run(self) -> None:
        from hinflow.data.import_videos import import_videos

        r = import_videos(self.src, self.out, self.task, self.views, self.tracker, self.tracker_checkpoint,
                          self.image_size, self.points_per_object, self.seed)
        print(f"{r['out']}: {r['episodes']} {r['kind']} episodes, {r['steps']} steps, flows from the {r['tracker']} tracker")
