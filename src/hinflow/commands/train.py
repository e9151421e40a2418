"""train-planner, pretrain and eval subcommands (thin wrappers over the library)."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated

import tyro

from hinflow.train.pretrain import PretrainConfig
from hinflow.train.online import OnlineConfig
from hinflow.pipeline.run import RunConfig
from hinflow.train.online_vpt import OnlineVPTConfig
from hinflow.compute import Device, Precision
from hinflow.errors import check_at_least
from hinflow.options import MaybePath
from hinflow.train.planner import TrainPlannerConfig


@dataclass
class TrainPlanner:
    """Train the flow planner on action-free videos; prints the held-out accuracy table."""

    cfg: Annotated[TrainPlannerConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=TrainPlannerConfig)

    def run(self) -> None:
        from hinflow.train.planner import train_planner

        print(json.dumps(train_planner(self.cfg), indent=2))


@dataclass
class Pretrain:
    """Behaviour-clone a policy (hinflow / atm-seg / atm-grid / bc) on the action-labelled demos."""

    cfg: Annotated[PretrainConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=PretrainConfig)

    def run(self) -> None:
        from hinflow.train.pretrain import pretrain

        print(json.dumps(pretrain(self.cfg), indent=2))


@dataclass
class Eval:
    """Roll a policy out over fixed seeds; writes episodes.csv, summary.json and MP4s with its flows."""

    policy: Path  # a policy checkpoint (pretrain's or online's policy.pt)
    planner: MaybePath = None  # default: the planner recorded in the policy checkpoint; `oracle`: oracle flows
    episodes: int = 50  # evaluation episodes, env seeds --seed, --seed + 1, ...
    seed: int = 0  # first env seed
    out: Path = Path("runs/eval")  # new folder for episodes.csv, summary.json and the videos
    videos: int = 2  # episodes saved as MP4 with their flows drawn (the first ones)
    workers: int = 0  # >1: episodes spread over this many processes (one per core)
    device: Device = "cpu"  # where this process acts (auto|cpu|cuda); worker processes act on the CPU
    precision: Precision = "auto"  # of acting: auto = bf16 on a CUDA GPU with bf16, fp32 on the CPU
    flow_noise: float = 0.0  # the paper's perturbation of the planner's flows, pixels at 128 px (0 = off)
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        check_at_least(self, 1, "episodes")
        check_at_least(self, 0, "videos", "workers", "flow_noise")

    def run(self) -> None:
        from hinflow.eval.rollouts import evaluate

        print(json.dumps(evaluate(self.policy, self.planner, self.episodes, self.seed, self.out, self.videos,
                                  workers=self.workers, device=self.device, precision=self.precision,
                                  progress=self.progress, flow_noise=self.flow_noise), indent=2))


@dataclass
class Online:
    """HinFlow's online phase: act on planner flows, relabel each episode in hindsight, imitate it."""

    cfg: Annotated[OnlineConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=OnlineConfig)

    def run(self) -> None:
        from hinflow.train.online import online

        s = online(self.cfg)
        print(json.dumps({k: v for k, v in s.items() if k != "history"}, indent=2))


@dataclass
class OnlineVPT:
    """The Online VPT baseline: IDM on demos pseudo-labels the videos, BC on them; rollouts refine the IDM."""

    cfg: Annotated[OnlineVPTConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=OnlineVPTConfig)

    def run(self) -> None:
        from hinflow.train.online_vpt import online_vpt

        s = online_vpt(self.cfg)
        print(json.dumps({k: v for k, v in s.items() if k not in ("history", "config")}, indent=2))


@dataclass
class Run:
    """Everything for one (task, method, seed): collect -> planner -> pretrain -> online -> eval -> summary."""

    cfg: Annotated[RunConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=RunConfig)

    def run(self) -> None:
        from hinflow.pipeline.run import run

        s = run(self.cfg)
        print(json.dumps({k: v for k, v in s.items() if k != "online"}, indent=2))
