"""show-flows: draw ground-truth flows of a scripted (or random) episode as an MP4 and a PNG strip."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from hinflow.errors import check_at_least
from hinflow.options import MaybeInt, TaskName


@dataclass
class ShowFlows:
    """Render one episode with its tracked query points (tails of past positions; rings = occluded)."""

    task: TaskName = "maniskill/place-sphere"
    out: Path = Path("runs/flows.mp4")  # the MP4; the PNG strip goes beside it
    policy: Literal["expert", "random"] = "expert"  # who acts: the scripted expert or uniform random actions
    seed: int = 0  # env seed of the episode
    image_size: int = 128  # camera resolution in pixels (square)
    every: int = 16  # re-sample query points every this many steps
    max_steps: MaybeInt = None  # default: until the expert is done, or the task horizon
    progress: bool = True  # progress bar on stderr

    def __post_init__(self) -> None:
        check_at_least(self, 1, "every", "max_steps")

    def run(self) -> None:
        from tqdm import tqdm

        from hinflow.envs import make_env
        from hinflow.envs.rollout import run_episode
        from hinflow.experts import make_expert
        from hinflow.tasks import get_task
        from hinflow.tracking import Clip, GroundTruthTracker
        from hinflow.tracking.label import default_samplers, label_clip
        from hinflow.viz import side_by_side_overlays, write_strip, write_video

        spec = get_task(self.task)
        env = make_env(spec.name, image_size=self.image_size)
        rng = np.random.default_rng(self.seed)
        holder = {}

        def on_reset(_obs):
            if self.policy == "expert":
                holder["expert"] = make_expert(spec.name, env, rng)

        def act(_obs):
            if self.policy == "expert":
                return holder["expert"].act()
            return env.action_space.sample()

        bar = tqdm(total=self.max_steps or spec.horizon, desc=f"{spec.name} episode", unit="step",
                   disable=not self.progress)

        def stop(ep):
            bar.update(1)
            done = self.policy == "expert" and holder["expert"].done
            return done and self.max_steps is None

        ep = run_episode(env, act, self.seed, self.max_steps, on_reset=on_reset, stop_when=stop)
        bar.close()
        samplers = default_samplers(spec, env.body_names, self.image_size)
        views = {}
        for view, sampler in samplers.items():
            clip = Clip.from_observations(ep.observations, view)
            fl = label_clip(clip, sampler, GroundTruthTracker(), rng, horizon=self.every)
            counts = [b.count for b in spec.bodies] if view == "third" else [sampler.num_points]
            views[view] = (clip.rgb, fl.tracks, fl.visible, counts)
        frames = side_by_side_overlays(views, self.every)
        video = write_video(self.out, frames)
        strip = write_strip(Path(self.out).with_suffix(".png"), frames)
        env.close()
        status = "succeeded" if ep.succeeded else "did not succeed"
        print(f"{spec.name}: {len(ep)} steps, episode {status}; wrote {video} and {strip}")
