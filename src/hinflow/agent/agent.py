"""HinFlowAgent: env observation -> action, the way the method acts at test time, as one object to deploy.

It keeps the frame stack, samples query points (task-centric on the third-person view, grid on the wrist, or
grid on both for ATM (grid)), asks the frozen planner for their next 16 positions, hands the first `flow_len`
of them to the policy and returns its temporally ensembled action.

`save_pretrained(folder)` writes `config.json` (everything needed to rebuild it: task, method, body names,
resolutions and both networks' configs) and `model.safetensors` (the policy's and the planner's weights), the
Hugging Face / LeRobot convention: the folder is all a robot needs, with no pickle and no path back to a
training run. `from_pretrained(folder)` loads it with no training code imported. Exploration (noise, gripper
flips, sticky gripper) is a wrapper used by the online phase only (hinflow.agent.exploration).
"""
from __future__ import annotations

import json
from collections import deque
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file

from hinflow.compute import autocast
from hinflow.data.datasets import push_padded, resize
from hinflow.envs import make_env
from hinflow.envs.base import VIEWS
from hinflow.errors import HinflowError
from hinflow.methods import get_method
from hinflow.planner.checkpoint import load_planner
from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer
from hinflow.policy.checkpoint import load_policy
from hinflow.policy.configuration import PolicyConfig
from hinflow.policy.modeling import FlowPolicy
from hinflow.runlog import check_new_out, save_model_folder
from hinflow.tasks import get_task
from hinflow.tracking.label import default_samplers
from hinflow.tracking.samplers import GridSampler, TaskCentricSampler

FORMAT = "hinflow-agent"
FORMAT_VERSION = 1
CONFIG_FILE, WEIGHTS_FILE = "config.json", "model.safetensors"


def make_query_samplers(method, spec, body_names, image_size: int) -> dict:
    """The paper's samplers (task-centric third view, grid wrist); ATM (grid) puts the grid on the third view too."""
    samplers = default_samplers(spec, body_names, image_size)
    if method.third_query == "grid":
        samplers["third"] = GridSampler(image_size)
    return samplers


class HinFlowAgent:
    def __init__(self, policy: FlowPolicy, planner: TrackTransformer | None, samplers: dict, task_id: int,
                 rng: np.random.Generator | None = None, env_image_size: int = 128, meta: dict | None = None):
        """`meta` (task, method, body_names) is what save_pretrained records to rebuild the samplers; agents
        made by `build` or `from_pretrained` have it."""
        self.policy, self.planner, self.samplers = policy.eval(), planner, samplers
        self.cfg = policy.cfg
        self.task_id = task_id
        self.rng = rng if rng is not None else np.random.default_rng(0)  # query-point sampling
        self.env_size = env_image_size
        self.meta = meta
        self.last_flows = None  # (V, L+1, N, 2) in [0, 1], for drawing
        self.last_inputs = None  # the policy's inputs at the last step (diagnostics ask it counterfactuals)
        self.precision = "fp32"  # of the planner's and the policy's forward passes (hinflow.compute)
        # The paper's flow-perturbation study (appendix "Perturbation Analysis on Flow Plan"): sigma in pixels of a
        # 128 px image; 0 = the planner's flows as they are. Never saved with the agent.
        self.flow_noise = 0.0
        self.reset()

    @classmethod
    def build(cls, policy: FlowPolicy, planner: TrackTransformer | None, method: str, task: str, body_names,
              env_image_size: int, task_id: int, rng: np.random.Generator | None = None) -> "HinFlowAgent":
        """The agent of a trained policy (and planner) for a task's scene, whose segmentation ids name `body_names`."""
        m, spec = get_method(method), get_task(task)
        if m.use_flows and planner is None:
            raise HinflowError(f"method {m.name} acts on planner flows: give it a planner")
        samplers = make_query_samplers(m, spec, list(body_names), env_image_size)
        return cls(policy, planner if m.use_flows else None, samplers, task_id, rng, env_image_size,
                   meta={"task": spec.name, "method": m.name, "body_names": list(body_names)})

    @classmethod
    def from_checkpoint(cls, policy_path: str | Path, planner_path: str | Path | None = None,
                        body_names=None, rng: np.random.Generator | None = None) -> "HinFlowAgent":
        """The agent of a policy checkpoint (`policy.pt` of pretraining or the online phase) and its planner (the
        one it records, unless given). The scene's body names are read from a fresh env of its task unless given."""
        policy, ckpt = load_policy(policy_path)
        planner = None
        if get_method(ckpt["method"]).use_flows:
            planner_path = planner_path or ckpt.get("planner")
            if planner_path is None:
                raise HinflowError(f"{policy_path} records no planner and its method {ckpt['method']} acts on planner "
                                   f"flows: give the planner checkpoint")
            planner = load_planner(planner_path)
        env_size = ckpt.get("env_image_size") or 128
        body_names = body_names or ckpt.get("body_names")  # recorded since agents could be saved
        if not body_names:
            env = make_env(ckpt["task"], image_size=env_size)
            body_names = list(env.body_names)
            env.close()
        return cls.build(policy, planner, ckpt["method"], ckpt["task"], body_names, env_size, ckpt["task_id"], rng)

    # -- acting ---------------------------------------------------------------------------------
    def reset(self) -> None:
        self.frames = {v: deque(maxlen=self.cfg.frame_stack) for v in VIEWS}
        self.proprio = deque(maxlen=self.cfg.frame_stack)
        planner_frames = getattr(getattr(self.planner, "cfg", None), "frames", 1)  # the oracle has no config
        self.planner_frames = {v: deque(maxlen=planner_frames) for v in VIEWS}  # at the planner's image size
        for s in self.samplers.values():
            s.reset()
        self.policy.reset()

    def observe(self, obs) -> None:
        """Add `obs` to the frame stacks the policy and planner read (policy_action does it before acting)."""
        for v in VIEWS:
            img = resize(obs["rgb"][v], self.cfg.image_size)
            push_padded(self.frames[v], img)
            if self.planner_frames[v].maxlen > 1:  # a one-frame planner reads only the observation it plans on
                small = resize(obs["rgb"][v], self.planner.cfg.image_size).transpose(2, 0, 1)
                push_padded(self.planner_frames[v], small)
        push_padded(self.proprio, obs["proprio"])

    def render_passes(self) -> dict[str, tuple[str, ...]] | None:
        """The camera passes this agent reads, for envs that can render fewer (LiberoEnv.render_only): RGB of both
        views for the policy and planner, segmentation where query points are drawn from it; None (everything)
        for planners that read the simulator (the oracle and those built on it lift points with depth)."""
        if getattr(self.planner, "is_oracle", False):
            return None
        return {v: ("rgb", "seg") if isinstance(self.samplers[v], TaskCentricSampler) else ("rgb",) for v in VIEWS}

    def query_points(self, obs) -> np.ndarray:
        """(V, N, 2) in [0, 1]: this step's query points on every view (task-centric or grid, per the method)."""
        return np.stack([self.samplers[v].sample(obs["seg"].get(v), self.rng) for v in VIEWS]) / self.env_size

    @torch.no_grad()
    def predict_flows(self, obs, pts: np.ndarray) -> np.ndarray:
        """(V, H, N, 2) in [0, 1]: the planner's whole horizon for query points `pts`, before any flow noise."""
        if getattr(self.planner, "is_oracle", False):  # hinflow.planner.oracle: reads the simulator, not pixels
            return (self.planner.predict_from_obs(obs, pts, rng=self.rng) if getattr(self.planner, "uses_rng", False)
                    else self.planner.predict_from_obs(obs, pts))
        return self.planner.predict(self.planner_input(obs), torch.from_numpy(pts).float(),
                                    torch.full((len(VIEWS),), self.task_id), torch.arange(len(VIEWS))).numpy()

    def plan(self, obs) -> np.ndarray:
        """(V, L+1, N, 2) in [0, 1]: query points and the planner's first flow_len predicted positions."""
        L = self.cfg.flow_len
        pts = self.query_points(obs)
        if not self.cfg.use_flows or self.planner is None:
            return np.zeros((len(VIEWS), L + 1, pts.shape[1], 2), np.float32)  # plain BC sees no flows
        pred = self.predict_flows(obs, pts)
        if self.flow_noise > 0:
            pred = pred + self.perturbation(pred.shape)
        return np.concatenate([pts[:, None], pred[:, :L]], 1).astype(np.float32)

    def planner_input(self, obs) -> torch.Tensor:
        """The planner's image input for `obs`: (V, 3, H, W), or (V, frames, 3, H, W) with the frames the agent saw
        before it (pushed by policy_action; an observation not pushed is planned on alone, its frame repeated)."""
        cfg = self.planner.cfg
        now = np.stack([resize(obs["rgb"][v], cfg.image_size).transpose(2, 0, 1) for v in VIEWS])
        if cfg.frames == 1:
            return torch.from_numpy(now)
        seen = [np.stack(self.planner_frames[v]) for v in VIEWS]
        if any(len(s) != cfg.frames or not np.array_equal(s[-1], n) for s, n in zip(seen, now)):
            return torch.from_numpy(np.repeat(now[:, None], cfg.frames, 1))
        return torch.from_numpy(np.stack(seen))

    def perturbation(self, shape) -> np.ndarray:
        """The paper's flow noise for predictions of `shape` (V, H, N, 2): per point one offset (dx, dy) ~
        N(0, flow_noise px), displacing future step i by i / H of it, so the query point stays where it is and
        the whole track bends one way. Drawn from the agent's generator after the query points."""
        V, H, N, _ = shape
        offset = self.rng.normal(0, self.flow_noise / 128, (V, 1, N, 2))
        return (np.arange(1, H + 1) / H)[None, :, None, None] * offset

    def model_inputs(self, flows: np.ndarray) -> dict:
        """The policy's inputs for the current step (frame stack, proprio stack) with the given flows."""
        return {
            "images": np.stack([np.stack(self.frames[v]).transpose(0, 3, 1, 2) for v in VIEWS]),
            "proprio": np.stack(self.proprio).astype(np.float32),
            "flows": flows,
        }

    def policy_action(self, obs) -> np.ndarray:
        """The policy's temporally ensembled action for one observation, before clipping (exploration adds to it)."""
        self.observe(obs)
        with autocast(self.policy.action_cls.device, self.precision):
            flows = self.plan(obs)
            self.last_flows = flows
            self.last_inputs = self.model_inputs(flows)
            return self.policy.select_action(self.last_inputs)

    def select_action(self, obs) -> np.ndarray:
        """One env observation (rgb and seg per view, proprio) -> the action to execute, in [-1, 1]."""
        return np.clip(self.policy_action(obs), -1, 1)

    def __call__(self, obs) -> np.ndarray:
        return self.select_action(obs)

    def to(self, device) -> "HinFlowAgent":
        self.policy.to(device)
        if self.planner is not None:
            self.planner.to(device)
        return self

    # -- saving and loading ---------------------------------------------------------------------
    def config(self) -> dict:
        if getattr(self.planner, "is_oracle", False):
            raise HinflowError("this agent acts on oracle flows, read from a live simulator's state: it cannot be "
                               "saved as a deployable agent")
        if self.meta is None:
            raise HinflowError("this agent was built from parts without its task and method: build it with "
                               "HinFlowAgent.build to save it")
        return {"format": FORMAT, "version": FORMAT_VERSION, **self.meta, "env_id": get_task(self.meta["task"]).env_id,
                "task_id": self.task_id, "env_image_size": self.env_size, "policy": asdict(self.policy.cfg),
                "planner": asdict(self.planner.cfg) if self.planner is not None else None}

    def save_pretrained(self, folder: str | Path) -> Path:
        """Write config.json and model.safetensors into a new folder (atomically: all of it or nothing)."""
        config = self.config()  # refuses what cannot be saved before anything is written
        folder = check_new_out(folder, "agent")
        tensors = {f"policy.{k}": v for k, v in self.policy.state_dict().items()}
        if self.planner is not None:
            tensors.update({f"planner.{k}": v for k, v in self.planner.state_dict().items()})
        return save_model_folder(folder, config, tensors, "agent")  # replaces an empty folder check_new_out let by

    @classmethod
    def from_pretrained(cls, folder: str | Path, device: str | torch.device = "cpu",
                        rng: np.random.Generator | None = None) -> "HinFlowAgent":
        folder = Path(folder)
        cfg_path, weights_path = folder / CONFIG_FILE, folder / WEIGHTS_FILE
        if not cfg_path.exists() or not weights_path.exists():
            raise HinflowError(f"{folder}: not a saved agent (expected {CONFIG_FILE} and {WEIGHTS_FILE}); a policy "
                               f"checkpoint (policy.pt) converts with `hinflow export-agent`")
        try:
            cfg = json.loads(cfg_path.read_text())
        except json.JSONDecodeError as e:
            raise HinflowError(f"{cfg_path}: not readable JSON ({e})") from None
        if cfg.get("format") != FORMAT or cfg.get("version") != FORMAT_VERSION:
            raise HinflowError(f"{cfg_path}: format {cfg.get('format')!r} version {cfg.get('version')!r}; this "
                               f"hinflow reads {FORMAT!r} version {FORMAT_VERSION}")
        try:
            tensors = load_file(str(weights_path))
        except (SafetensorError, OSError) as e:
            raise HinflowError(f"{weights_path}: not a readable safetensors file ({e})") from None
        policy = FlowPolicy(PolicyConfig(**cfg["policy"]))
        policy.load_state_dict({k[len("policy."):]: v for k, v in tensors.items() if k.startswith("policy.")})
        planner = None
        if cfg["planner"] is not None:
            planner = TrackTransformer(PlannerConfig(**cfg["planner"]))
            planner.load_state_dict({k[len("planner."):]: v for k, v in tensors.items() if k.startswith("planner.")})
            planner.eval()
        agent = cls.build(policy, planner, cfg["method"], cfg["task"], cfg["body_names"], cfg["env_image_size"],
                          cfg["task_id"], rng)
        return agent.to(torch.device(device))
