import numpy as np
import pytest
import torch

from hinflow.data.datasets import PolicyDataset
from hinflow.policy.configuration import PolicyConfig
from hinflow.policy.ensemble import TemporalEnsembler, ensemble_weights
from hinflow.policy.modeling import FlowPolicy
from test_data_format import _episode


def _tiny(**kw):
    return PolicyConfig(image_size=32, points_per_view=5, dim=32, spatial_depth=1, temporal_depth=1, heads=2,
                        head_hidden=64, conv_channels=8, **kw)


def test_shapes_and_causal_mask():
    cfg = _tiny()
    m = FlowPolicy(cfg)
    ds = PolicyDataset([_episode(T=6, N=5, H=32)])
    batch = {k: torch.stack([ds[i][k] for i in range(4)]) for k in ds[0]}
    assert m.predict_chunk(batch).shape == (4, 5, 4)
    assert m.causal.shape == (6, 6) and torch.isinf(m.causal[0, 1]) and m.causal[1, 0] == 0
    # the current action token must not depend on... nothing after it exists; but an older frame's image must
    # matter, and flows must matter only when use_flows is on
    b2 = dict(batch, flows=torch.rand_like(batch["flows"]))
    assert not torch.allclose(m.predict_chunk(batch), m.predict_chunk(b2))
    bc = FlowPolicy(_tiny(use_flows=False))
    torch.testing.assert_close(bc.predict_chunk(batch), bc.predict_chunk(b2))
    b3 = dict(batch, images=batch["images"].clone())
    b3["images"][:, :, 0] = 0  # change only the older frame of the stack
    assert not torch.allclose(m.predict_chunk(batch), m.predict_chunk(b3))


def test_tiny_policy_overfits_one_demo():
    torch.manual_seed(0)
    ds = PolicyDataset([_episode(T=8, N=5, H=32)])
    m = FlowPolicy(_tiny())
    batch = {k: torch.stack([ds[i][k] for i in range(len(ds))]) for k in ds[0]}
    batch["actions"] = batch["actions"] * 2 - 1
    opt = torch.optim.Adam(m.parameters(), 1e-3)
    first = m(batch)[0].item()
    for _ in range(300):
        loss, _ = m(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss.item() < 1e-3 < first


def test_ensemble_weights_documented_values():
    w = ensemble_weights(5, 0.01)
    expect = np.exp(-0.01 * np.arange(5))
    np.testing.assert_allclose(w, expect / expect.sum())
    assert w[0] > w[-1]  # the oldest prediction weighs most


def test_temporal_ensembler_averages_overlapping_chunks():
    e = TemporalEnsembler(chunk=3, m=0.0)
    a0 = e.update(np.array([[0.0], [1.0], [2.0]]))
    a1 = e.update(np.array([[10.0], [11.0], [12.0]]))
    a2 = e.update(np.array([[20.0], [21.0], [22.0]]))
    a3 = e.update(np.array([[30.0], [31.0], [32.0]]))
    assert a0 == 0.0 and a1 == pytest.approx((1 + 10) / 2) and a2 == pytest.approx((2 + 11 + 20) / 3)
    assert a3 == pytest.approx((12 + 21 + 30) / 3)  # the first chunk has expired
    e.reset()
    assert e.update(np.array([[5.0], [0.0], [0.0]])) == 5.0


def test_select_action_deterministic_after_reset():
    m = FlowPolicy(_tiny()).eval()
    ds = PolicyDataset([_episode(T=6, N=5, H=32)])
    obs = [{k: ds[i][k] for k in ("images", "proprio", "flows")} for i in range(4)]
    m.reset()
    first = [m.select_action(o) for o in obs]
    m.reset()
    second = [m.select_action(o) for o in obs]
    np.testing.assert_array_equal(np.stack(first), np.stack(second))
    assert first[0].shape == (4,) and np.abs(np.stack(first)).max() <= 1


def test_displacement_flow_encoding_keeps_start_and_scales_motion():
    from hinflow.policy.modeling import flow_features

    flows = torch.rand(3, 2, 9, 5, 2)
    cfg = _tiny()
    assert cfg.flow_encoding == "displacement"
    f = flow_features(flows, cfg)
    assert f.shape == flows.shape
    torch.testing.assert_close(f[:, :, 0], flows[:, :, 0] * 2 - 1)
    torch.testing.assert_close(f[:, :, 1:], (flows[:, :, 1:] - flows[:, :, :1]) * cfg.flow_disp_scale)
    # a translated flow keeps its motion features: only the start changes
    g = flow_features(flows + 0.1, cfg)
    torch.testing.assert_close(g[:, :, 1:], f[:, :, 1:])
    torch.testing.assert_close(flow_features(flows, _tiny(flow_encoding="positions")), flows * 2 - 1)
    with pytest.raises(ValueError, match="flow_encoding"):
        flow_features(flows, _tiny(flow_encoding="bogus"))


def test_checkpoint_without_flow_encoding_loads_as_positions(tmp_path):
    from dataclasses import asdict

    from hinflow.policy.checkpoint import load_policy
    from hinflow.runlog import save_checkpoint

    cfg = asdict(_tiny())
    del cfg["flow_encoding"]  # written before the field existed
    save_checkpoint(tmp_path / "old.pt", {"kind": "policy", "config": cfg,
                                          "state_dict": FlowPolicy(_tiny()).state_dict()})
    policy, _ = load_policy(tmp_path / "old.pt")
    assert policy.cfg.flow_encoding == "positions"


def test_a_policy_reads_the_flows_of_its_flow_views_only():
    ds = PolicyDataset([_episode(T=6, N=5, H=32)])
    batch = {k: torch.stack([ds[i][k] for i in range(4)]) for k in ds[0]}
    torch.manual_seed(0)
    third = FlowPolicy(_tiny(flow_views=("third",)))
    moved = {v: dict(batch, flows=batch["flows"].clone()) for v in (0, 1)}
    for v, b in moved.items():
        b["flows"][:, v, 1:] += 0.05  # that camera's points all move elsewhere
    torch.testing.assert_close(third.predict_chunk(moved[1]), third.predict_chunk(batch))  # wrist flows unread
    assert not torch.allclose(third.predict_chunk(moved[0]), third.predict_chunk(batch))
    both = FlowPolicy(_tiny())
    assert not torch.allclose(both.predict_chunk(moved[1]), both.predict_chunk(batch))
