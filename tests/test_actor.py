import numpy as np
import torch

from hinflow.agent import HinFlowAgent, with_exploration
from hinflow.policy.configuration import PolicyConfig
from hinflow.policy.modeling import FlowPolicy
from hinflow.tracking.samplers import GridSampler


def _actor(**kw):
    torch.manual_seed(0)  # same weights for every actor, so their outputs are comparable
    cfg = PolicyConfig(image_size=32, use_flows=False, dim=32, spatial_depth=1, temporal_depth=1, heads=2,
                       head_hidden=32, conv_channels=8)
    samplers = {"third": GridSampler(64), "wrist": GridSampler(64)}
    return with_exploration(HinFlowAgent(FlowPolicy(cfg), None, samplers, 0, np.random.default_rng(0), env_image_size=64),
                            **kw)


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


def test_sticky_gripper_holds_each_new_state():
    """Once the (noisy) gripper command changes sign, the new state is held for `sticky_gripper` steps."""
    rng = np.random.default_rng(2)
    obs = [_obs(rng) for _ in range(40)]
    noisy = _actor(noise_std=2.0)  # large noise: the sign of the raw command flips often
    raw = np.array([noisy(o)[-1] for o in obs])
    signs = np.sign(raw)
    assert (signs[1:] != signs[:-1]).sum() >= 5
    g = np.array([f[-1] for f in map(_actor(noise_std=2.0, sticky_gripper=4), obs)])
    executed = np.sign(g)
    changes = np.nonzero(executed[1:] != executed[:-1])[0] + 1
    assert len(changes) >= 2
    for c in changes:
        assert g[c] in (-1.0, 1.0)
        assert (executed[c:c + 4] == executed[c]).all()  # held for 4 steps after the change
    assert (np.diff(changes) >= 4).all()
    assert (executed[changes] == signs[changes]).all()  # a change follows what the noisy policy asked


def test_last_inputs_are_what_the_policy_acted_on():
    """Diagnostics (benchmarks/release_probe.py) re-ask the policy with actor.last_inputs: they must reproduce the
    step's action chunk, frame stack and all."""
    rng = np.random.default_rng(3)
    actor = _actor()
    seen = []
    real = actor.policy.predict_chunk
    actor.policy.predict_chunk = lambda batch: seen.append(batch) or real(batch)
    for o in [_obs(rng) for _ in range(3)]:
        actor(o)
    x = actor.last_inputs
    assert x["images"].shape[:2] == (2, actor.cfg.frame_stack)
    for k, v in x.items():
        assert torch.equal(seen[-1][k][0], torch.as_tensor(v))
    assert not np.array_equal(x["images"][:, -1], x["images"][:, 0])  # the stack holds two different frames
