from hinflow.tracking.base import Clip, Tracker, TrackerInputError  # noqa: F401
from hinflow.tracking.gt import GroundTruthTracker  # noqa: F401
from hinflow.tracking.samplers import GridSampler, TaskCentricSampler, sample_frames  # noqa: F401
from hinflow.tracking.factory import TRACKERS, make_tracker  # noqa: F401
from hinflow.tracking.lk import LucasKanadeTracker  # noqa: F401
