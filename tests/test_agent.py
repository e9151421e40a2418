"""The deployable agent: saved as config.json + safetensors, loaded with no training code, acting as evaluated."""
import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from hinflow.errors import HinflowError

# A fresh process that imports only hinflow.agent, acts on saved observations and reports what else it imported.
FRESH_PROCESS = r"""
import json, sys
import numpy as np
import torch
from hinflow.agent import HinFlowAgent

torch.set_num_threads(int(sys.argv[3]))  # the testing process's: a reduction split over other threads rounds otherwise

agent = HinFlowAgent.from_pretrained(sys.argv[1])
data = np.load(sys.argv[2], allow_pickle=False)
agent.reset()
actions = []
for t in range(data["rgb_third"].shape[0]):
    obs = {"rgb": {"third": data["rgb_third"][t], "wrist": data["rgb_wrist"][t]},
           "seg": {"third": data["seg_third"][t], "wrist": data["seg_wrist"][t]}, "proprio": data["proprio"][t]}
    actions.append(agent.select_action(obs).tolist())
training = sorted(m for m in sys.modules if m.startswith(("hinflow.train", "hinflow.pipeline", "hinflow.eval", "hinflow.diagnose"))
                  or m in ("hinflow.cli", "hinflow.envs.maniskill", "hinflow.envs.libero"))
print(json.dumps({"actions": actions, "training_modules": training}))
"""


def observations(env, size: int, steps: int = 6) -> list[dict]:
    """Real observations of `env` at `size` px (rgb by area, segmentation by nearest sampling)."""
    obs, _ = env.reset(seed=4)
    out, rng = [], np.random.default_rng(0)
    for _ in range(steps):
        k = env.image_size // size
        out.append({"rgb": {v: cv2.resize(obs["rgb"][v], (size, size), interpolation=cv2.INTER_AREA) for v in obs["rgb"]},
                    "seg": {v: obs["seg"][v][::k, ::k] for v in obs["seg"]}, "proprio": obs["proprio"]})
        obs, *_ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
    return out


def act_in_fresh_process(agent_dir, obs: list[dict], tmp_path) -> dict:
    np.savez(tmp_path / "obs.npz", **{f"{k}_{v}": np.stack([o[k][v] for o in obs]) for k in ("rgb", "seg")
                                      for v in ("third", "wrist")}, proprio=np.stack([o["proprio"] for o in obs]))
    import torch

    r = subprocess.run([sys.executable, "-c", FRESH_PROCESS, str(agent_dir), str(tmp_path / "obs.npz"),
                        str(torch.get_num_threads())],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def assert_acts_like_its_evaluation(agent_dir, policy_path, env, obs, tmp_path) -> None:
    """The saved agent, in a fresh process with only hinflow.agent imported, gives the actions the evaluation's
    acting path (build_actor on the policy checkpoint) gives, bit for bit."""
    from hinflow.eval.rollouts import build_actor

    assert sorted(p.name for p in agent_dir.iterdir()) == ["config.json", "model.safetensors"]  # no pickle
    fresh = act_in_fresh_process(agent_dir, obs, tmp_path)
    assert fresh["training_modules"] == []

    class Scene:  # the env the checkpoint was trained in, at its resolution
        spec_, body_names, image_size = env.spec_, env.body_names, obs[0]["rgb"]["third"].shape[0]

    actor = build_actor(policy_path, None, Scene, np.random.default_rng(0))
    actor.reset()
    expected = [actor(o).tolist() for o in obs]
    assert fresh["actions"] == expected


@pytest.mark.sim
def test_saved_agent_acts_in_a_fresh_process_like_the_policy_it_was_saved_from(tiny_pipeline, place_sphere_env,
                                                                                tmp_path):
    from hinflow.agent import HinFlowAgent

    agent = HinFlowAgent.from_checkpoint(tiny_pipeline["policy"])
    assert agent.meta["body_names"] == list(place_sphere_env.body_names)  # recorded by pretraining
    folder = agent.save_pretrained(tmp_path / "agent")
    cfg = json.loads((folder / "config.json").read_text())
    assert cfg["format"] == "hinflow-agent" and cfg["task"] == "maniskill/place-sphere" and cfg["planner"] is not None
    obs = observations(place_sphere_env, agent.env_size)
    assert_acts_like_its_evaluation(folder, tiny_pipeline["policy"], place_sphere_env, obs, tmp_path)
    with pytest.raises(HinflowError, match="choose another --out"):  # a saved agent is never overwritten
        agent.save_pretrained(folder)


def test_loading_refuses_what_is_not_a_saved_agent(tmp_path):
    from hinflow.agent import HinFlowAgent

    with pytest.raises(HinflowError, match="not a saved agent"):
        HinFlowAgent.from_pretrained(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"format": "lerobot", "version": 1}))
    (tmp_path / "model.safetensors").write_bytes(b"\0" * 16)
    with pytest.raises(HinflowError, match="this hinflow reads 'hinflow-agent'"):
        HinFlowAgent.from_pretrained(tmp_path)
    (tmp_path / "config.json").write_text(json.dumps({"format": "hinflow-agent", "version": 1}))
    with pytest.raises(HinflowError, match="not a readable safetensors file"):
        HinFlowAgent.from_pretrained(tmp_path)


def test_exploration_is_a_wrapper_the_deployed_agent_does_not_carry():
    import torch

    from hinflow.agent import ExploringAgent, HinFlowAgent, with_exploration
    from hinflow.policy.configuration import PolicyConfig
    from hinflow.policy.modeling import FlowPolicy
    from hinflow.tracking.samplers import GridSampler

    torch.manual_seed(0)
    cfg = PolicyConfig(image_size=32, use_flows=False, dim=32, spatial_depth=1, temporal_depth=1, heads=2,
                       head_hidden=32, conv_channels=8)
    agent = HinFlowAgent(FlowPolicy(cfg), None, {"third": GridSampler(64), "wrist": GridSampler(64)}, 0,
                         np.random.default_rng(0), env_image_size=64)
    assert with_exploration(agent) is agent
    noisy = with_exploration(agent, noise_std=0.5)
    assert isinstance(noisy, ExploringAgent) and noisy.policy is agent.policy
    noisy.rng = np.random.default_rng(3)  # the episode's noise stream is the agent's own
    assert agent.rng is noisy.rng
    rng = np.random.default_rng(1)
    obs = {"rgb": {v: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for v in ("third", "wrist")}, "seg": {},
           "proprio": rng.random(8).astype(np.float32)}
    noisy.reset()
    a = noisy(obs)
    agent.reset()
    assert not np.array_equal(a, agent(obs)) and np.all(np.abs(a) <= 1)


def test_a_two_frame_planner_is_given_the_frame_the_agent_saw_before():
    import torch

    from hinflow.agent import HinFlowAgent
    from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer
    from hinflow.policy.configuration import PolicyConfig
    from hinflow.policy.modeling import FlowPolicy
    from hinflow.tracking.samplers import GridSampler

    torch.manual_seed(0)
    cfg = PolicyConfig(image_size=32, dim=32, spatial_depth=1, temporal_depth=1, heads=2, head_hidden=32,
                       conv_channels=8)
    planner = TrackTransformer(PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2, frames=2))
    seen = []
    predict = planner.predict
    planner.predict = lambda image, *a: (seen.append(image.clone()), predict(image, *a))[1]
    agent = HinFlowAgent(FlowPolicy(cfg), planner, {"third": GridSampler(64), "wrist": GridSampler(64)}, 0,
                         np.random.default_rng(0), env_image_size=64)
    rng = np.random.default_rng(1)
    frames = [{v: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for v in ("third", "wrist")} for _ in range(3)]
    agent.reset()
    for rgb in frames:
        agent({"rgb": rgb, "seg": {}, "proprio": np.zeros(8, np.float32)})
    small = [np.stack([cv2.resize(f[v], (32, 32), interpolation=cv2.INTER_AREA).transpose(2, 0, 1)
                       for v in ("third", "wrist")]) for f in frames]
    assert [s.shape for s in seen] == [(2, 2, 3, 32, 32)] * 3  # (views, frames, 3, H, W)
    np.testing.assert_array_equal(seen[0].numpy(), np.stack([small[0], small[0]], 1))  # the first frame, repeated
    np.testing.assert_array_equal(seen[2].numpy(), np.stack([small[1], small[2]], 1))
    agent.reset()  # a new episode starts from its own first frame
    agent({"rgb": frames[2], "seg": {}, "proprio": np.zeros(8, np.float32)})
    np.testing.assert_array_equal(seen[3].numpy(), np.stack([small[2], small[2]], 1))


def test_a_plan_is_the_query_points_and_the_first_flow_len_steps_of_the_planner_horizon():
    import torch

    from hinflow.agent import HinFlowAgent
    from hinflow.planner.track_transformer import PlannerConfig, TrackTransformer
    from hinflow.policy.configuration import PolicyConfig
    from hinflow.policy.modeling import FlowPolicy
    from hinflow.tracking.samplers import GridSampler

    torch.manual_seed(0)
    cfg = PolicyConfig(image_size=32, dim=32, spatial_depth=1, temporal_depth=1, heads=2, head_hidden=32,
                       conv_channels=8, flow_len=8)
    planner = TrackTransformer(PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2))
    agent = HinFlowAgent(FlowPolicy(cfg), planner, {"third": GridSampler(64), "wrist": GridSampler(64)}, 0,
                         np.random.default_rng(0), env_image_size=64)
    rng = np.random.default_rng(1)
    obs = {"rgb": {v: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for v in ("third", "wrist")}, "seg": {},
           "proprio": np.zeros(8, np.float32)}
    agent.reset()
    agent.observe(obs)
    plan = agent.plan(obs)
    pts = agent.query_points(obs)
    horizon = agent.predict_flows(obs, pts)
    assert plan.shape == (2, 9, pts.shape[1], 2) and horizon.shape == (2, 16, pts.shape[1], 2)
    np.testing.assert_allclose(plan[:, 0], pts, atol=1e-6)
    np.testing.assert_allclose(plan[:, 1:], horizon[:, :8], atol=1e-6)
