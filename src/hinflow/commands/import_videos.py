"""import-videos: a folder of your own episodes (videos, optional actions and masks) -> HDF5 with flow labels."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from hinflow.options import MaybeInt, MaybePath, task_names
from hinflow.tracking.factory import TrackerName


@dataclass
class ImportVideos:
    """Import episodes recorded outside simulation; flows come from a video tracker. The folder layout is in
    docs/data_format.md ("Importing your own videos")."""

    src: tyro.conf.Positional[Path]  # one sub-folder per episode
    out: Path  # new dataset folder (must not exist)
    task: Annotated[str, tyro.conf.arg(
        metavar="TASK", help=f"a registered task ({task_names()}) lends its point counts; any other name starts a "
                             f"new task")] = "real/my-task"
    views: tuple[str, ...] = ("third", "wrist")  # camera sub-folders of each episode, third-person first
    tracker: TrackerName = "lk"  # labels the flows: lk (OpenCV Lucas-Kanade) or cotracker (needs a checkpoint)
    tracker_checkpoint: MaybePath = None  # CoTracker3 checkpoint file for --tracker cotracker
    image_size: int = 128  # frames are resized to this many pixels (square)
    points_per_object: MaybeInt = None  # default: the task's counts, else 10
    seed: int = 0  # query-point sampling
    progress: bool = True  # progress bar on stderr

    def run(self) -> None:
        from hinflow.data.import_videos import import_videos

        r = import_videos(self.src, self.out, self.task, self.views, self.tracker, self.tracker_checkpoint,
                          self.image_size, self.points_per_object, self.seed, progress=self.progress)
        print(f"{r['out']}: {r['episodes']} {r['kind']} episodes, {r['steps']} steps, flows from the {r['tracker']} tracker")
