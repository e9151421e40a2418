"""Trackers by name, for the CLI's --tracker flag."""
from __future__ import annotations

from pathlib import Path
from typing import Literal

from hinflow.tracking.base import Tracker, TrackerInputError

TrackerName = Literal["gt", "lk", "cotracker"]
TRACKERS = ("gt", "lk", "cotracker")


def make_tracker(name: str, checkpoint: Path | None = None) -> Tracker:
    """gt: simulator ground truth (needs depth, segmentation, poses); lk: OpenCV Lucas-Kanade on the video;
    cotracker: CoTracker3 from a local checkpoint."""
    if name == "gt":
        from hinflow.tracking.gt import GroundTruthTracker

        return GroundTruthTracker()
    if name == "lk":
        from hinflow.tracking.lk import LucasKanadeTracker

        return LucasKanadeTracker()
    if name == "cotracker":
        from hinflow.tracking.cotracker import CoTrackerTracker

        return CoTrackerTracker(checkpoint)
    raise TrackerInputError(f"unknown tracker {name!r}; choose one of {', '.join(TRACKERS)}")
