import numpy as np
import torch

from hinflow.algos.actor import FlowActor
from hinflow.policy.configuration import PolicyConfig
from hinflow.policy.modeling import FlowPolicy
from hinflow.tracking.samplers import GridSampler


def _actor(**kw):
    torch.manual_seed(0)  # same weights for every actor, so their outputs are comparable
    cfg = PolicyConfig(image_size=32, use_flows=False, dim=32, spatial_depth=1, temporal_depth=1, heads=2,
                       head_hidden=32, conv_channels=8)
    samplers = {"third": GridSampler(64), "wrist": GridSampler(64)}
    return FlowActor(FlowPolicy(cfg), None, samplers, 0, np.random.default_rng(0), env_image_size=64, **kw)


def _obs(rng):
    return {"rgb": {v: rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for v in ("third", "wrist")},
            "seg": {}, "proprio": rng.random(8).astype(np.float32)}


def test_gripper_exploration_flips_and_holds():
    rng = np.random.default_rng(1)
    obs = [_obs(rng) for _ in range(12)]
    plain = _actor()
    raw = np.array([plain(o)[-1] for o in obs])
    assert not np.isin(raw, [-1.0, 1.0]).all()  # the policy's own gripper command is continuous
    flip = _actor(gripper_flip_prob=1.0, gripper_hold=4)
    g = np.array([flip(o)[-1] for o in obs])
    assert np.isin(g, [-1.0, 1.0]).all()
    # held for 4 steps at a time, and each hold opposes what the policy asked at its first step
    for start in range(0, 12, 4):
        assert len(set(g[start:start + 4])) == 1
        assert g[start] == (-1.0 if raw[start] > 0 else 1.0)
    assert np.array_equal(_actor(gripper_flip_prob=0.0)(obs[0]), _actor()(obs[0]))
