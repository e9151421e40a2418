"""export / import: episode folders to and from other tools' layouts (ATM's, LeRobot's; docs/data_format.md)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from hinflow.errors import HinflowError
from hinflow.options import MaybeInt, MaybePath, task_names
from hinflow.tracking.factory import TrackerName

Format = Literal["atm", "lerobot"]


@dataclass
class Export:
    """Write an episode folder in another tool's layout. atm: a task folder ATM's dataloaders read as they are
    (demo_<i>.hdf5, images/, train/ and val/ links); the query points of every 8th step are followed forward and
    back through the whole video by --tracker, since ATM keeps one point set per episode and samples among the
    points visible at each step. lerobot: a LeRobotDataset v3.0 folder
    (parquet frames, one MP4 per camera, meta/), our flows as extra features."""

    src: tyro.conf.Positional[Path]  # an episode folder (hinflow collect, import-videos, import)
    out: Path  # new folder
    format: Format = "atm"  # the layout to write
    tracker: TrackerName = "lk"  # atm: follows the points through the video: lk, or cotracker (needs a checkpoint)
    tracker_checkpoint: MaybePath = None  # CoTracker3 checkpoint file for --tracker cotracker
    val_fraction: float = 0.1  # atm: share of the episodes linked into val/ (the last ones), the rest into train/
    robot_type: str = "panda"  # lerobot: info.json's robot_type
    progress: bool = True  # progress bar on stderr

    def run(self) -> None:
        if self.format == "lerobot":
            from hinflow.data.lerobot import export_lerobot

            r = export_lerobot(self.src, self.out, self.robot_type, self.progress)
            print(f"{r['out']}: {r['episodes']} episodes, {r['frames']} frames as a LeRobot v3.0 dataset "
                  f"(cameras {', '.join(r['views'])})")
            return
        from hinflow.data.atm import export_atm

        r = export_atm(self.src, self.out, self.tracker, self.tracker_checkpoint, self.val_fraction, self.progress)
        print(f"{r['out']}: {r['episodes']} episodes in ATM's layout ({r['train']} train, {r['val']} val), "
              f"whole-video tracks from {r['tracker']}")


@dataclass
class Import:
    """Read a folder in another tool's layout into an episode folder. atm: an ATM task folder (demo_<i>.hdf5);
    its fixed point tracks become per-step flow labels exactly. lerobot: a LeRobotDataset v3.0 folder with two
    cameras; its flows are labelled by --tracker (as import-videos does). Our own exports come back with theirs."""

    src: tyro.conf.Positional[Path]  # atm: the folder holding the *.hdf5 files; lerobot: the dataset's root
    out: Path  # new episode folder
    format: Format = "atm"  # the layout to read
    task: Annotated[str | None, tyro.conf.arg(
        metavar="TASK", help_behavior_hint=lambda d: "",
        help=f"the task of files that do not name it (ATM's own): a registered task ({task_names()}) or a new "
             f"name; files exported by hinflow name theirs")] = None
    kind: Annotated[Literal["demos", "videos"] | None, tyro.conf.arg(
        metavar="{demos,videos}", help_behavior_hint=lambda d: "",
        help="videos: drop ATM's actions (action-free videos for the planner); default: demos, with their actions")] = None
    max_points: MaybeInt = None  # atm: keep this many points per view (visible ones first); default: all
    seed: int = 0  # atm: which points --max-points keeps
    cameras: Annotated[tuple[str, ...], tyro.conf.arg(
        metavar="THIRD WRIST", help_behavior_hint=lambda d: "",
        help="lerobot: the two video features, third-person first (e.g. observation.images.front "
             "observation.images.wrist); default: the dataset's first two")] = ()
    tracker: TrackerName = "lk"  # lerobot: labels the flows: lk, or cotracker (needs a checkpoint)
    tracker_checkpoint: MaybePath = None  # CoTracker3 checkpoint file for --tracker cotracker
    image_size: int = 128  # lerobot: frames are resized to this many pixels (square)
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        if self.cameras and len(self.cameras) != 2:
            raise HinflowError(f"--cameras takes two video features (third-person first), got {list(self.cameras)}")

    def run(self) -> None:
        if self.format == "lerobot":
            from hinflow.data.lerobot import import_lerobot

            r = import_lerobot(self.src, self.out, self.task, self.cameras or None, self.kind, self.tracker,
                               self.tracker_checkpoint, self.image_size, self.progress)
            print(f"{r['out']}: {r['episodes']} {r['kind']} episodes, {r['steps']} steps, flows {r['flows']}")
            return
        from hinflow.data.atm import import_atm

        r = import_atm(self.src, self.out, self.task, self.kind, self.max_points, self.seed, self.progress)
        print(f"{r['out']}: {r['episodes']} {r['kind']} episodes, {r['steps']} steps")
