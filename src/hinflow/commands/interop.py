"""export / import: episode folders to and from other tools' layouts (ATM's, docs/data_format.md)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import tyro

from hinflow.options import MaybeInt, MaybePath, task_names
from hinflow.tracking.factory import TrackerName

Format = Literal["atm"]


@dataclass
class Export:
    """Write an episode folder in another tool's layout. atm: a task folder ATM's dataloaders read as they are
    (demo_<i>.hdf5, images/, train/ and val/ links); each view's first query points are followed through the
    whole video by --tracker, since ATM keeps one point set per episode."""

    src: tyro.conf.Positional[Path]  # an episode folder (hinflow collect, import-videos, import)
    out: Path  # new folder
    format: Format = "atm"  # the layout to write
    tracker: TrackerName = "lk"  # follows the points through the video: lk, or cotracker (needs a checkpoint)
    tracker_checkpoint: MaybePath = None  # CoTracker3 checkpoint file for --tracker cotracker
    val_fraction: float = 0.1  # share of the episodes linked into val/ (the last ones), the rest into train/
    progress: bool = True  # progress bar on stderr

    def run(self) -> None:
        from hinflow.data.atm import export_atm

        r = export_atm(self.src, self.out, self.tracker, self.tracker_checkpoint, self.val_fraction, self.progress)
        print(f"{r['out']}: {r['episodes']} episodes in ATM's layout ({r['train']} train, {r['val']} val), "
              f"whole-video tracks from {r['tracker']}")


@dataclass
class Import:
    """Read a folder in another tool's layout into an episode folder. atm: an ATM task folder (demo_<i>.hdf5);
    its fixed point tracks become per-step flow labels exactly, and files exported by hinflow come back as they were."""

    src: tyro.conf.Positional[Path]  # the folder holding the *.hdf5 files
    out: Path  # new episode folder
    format: Format = "atm"  # the layout to read
    task: Annotated[str | None, tyro.conf.arg(
        metavar="TASK", help_behavior_hint=lambda d: "",
        help=f"the task of files that do not name it (ATM's own): a registered task ({task_names()}) or a new "
             f"name; files exported by hinflow name theirs")] = None
    kind: Annotated[Literal["demos", "videos"] | None, tyro.conf.arg(
        metavar="{demos,videos}", help_behavior_hint=lambda d: "",
        help="videos: drop ATM's actions (action-free videos for the planner); default: demos, with their actions")] = None
    max_points: MaybeInt = None  # keep this many points per view (visible ones first); default: all
    seed: int = 0  # which points --max-points keeps
    progress: bool = True  # progress bar on stderr

    def run(self) -> None:
        from hinflow.data.atm import import_atm

        r = import_atm(self.src, self.out, self.task, self.kind, self.max_points, self.seed, self.progress)
        print(f"{r['out']}: {r['episodes']} {r['kind']} episodes, {r['steps']} steps")
