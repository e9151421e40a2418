"""collect: scripted-expert episodes -> one HDF5 file each, labelled with ground-truth flows."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from hinflow.errors import check_at_least, check_within
from hinflow.options import MaybeInt, TaskName


@dataclass
class Collect:
    """Collect action-free videos (planner data) or action-labelled demos (policy data) with a scripted expert."""

    task: TaskName = "maniskill/place-sphere"
    episodes: int = 10  # episodes to write (failed expert attempts are retried with fresh seeds)
    kind: Literal["videos", "demos"] = "videos"  # videos: action-free (planner data); demos: with actions (policy data)
    out: Path = Path("runs/data/place-sphere/videos")  # new dataset folder (or one to --resume)
    seed: MaybeInt = None  # base env seed; default 1000000 for videos, 2000000 for demos (eval uses 0, 1, ...)
    resume: bool = False  # continue an interrupted collection in --out
    image_size: int = 128  # camera resolution in pixels (square); training resizes
    action_noise: float = 0.0  # Gaussian noise on the expert's translation actions (videos only, for diversity)
    keep_failures: bool = False  # also store episodes where the expert failed
    workers: int = 1  # expert processes, each with its own env (same seeds and order for any number)
    # Independent draws of query points stored per step; training picks one per sample (demos: more flows from
    # the same few episodes; the authors' code keeps 16)
    point_sets: int = 1
    # videos: the expert's randomised paths at one speed and without random pauses, so that when the gripper closes
    # or opens is not random given the frame (--no-fixed-timing: with them, as the stock-task experiments' video sets)
    fixed_timing: bool = True
    # videos: the chance that a step before the first grasp is knocked off course (N(0, --kick-noise) on each
    # translation action); the expert recovers, so the planner also sees the way back from off its path
    kick_prob: float = 0.0
    kick_noise: float = 0.3  # size of a kick, in translation-action units (0.1 m each on ManiSkill)
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        check_at_least(self, 1, "episodes", "workers", "point_sets")
        check_at_least(self, 0, "action_noise", "kick_noise")
        check_within(self, "kick_prob", 0, 1)

    def run(self) -> None:
        from hinflow.data.collect import collect

        m = collect(self.task, self.episodes, self.kind, self.out, self.seed, self.resume, self.image_size,
                    self.action_noise, self.keep_failures, progress=self.progress, workers=self.workers,
                    point_sets=self.point_sets, fixed_timing=self.fixed_timing,
                    kick_prob=self.kick_prob, kick_noise=self.kick_noise)
        print(f"{self.out}: {m['written']} {self.kind} episodes of {m['task']}; expert success "
              f"{m['successes']}/{m['attempts']} = {m['expert_success_rate']:.1%}")
