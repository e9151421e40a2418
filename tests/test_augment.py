import numpy as np
import torch

from hinflow.data.augment import AugmentConfig, augment, colour_jitter, random_shift


def _dots(B=6, H=64):
    """Black images with one white pixel each, and a track point at that pixel's centre."""
    rng = np.random.default_rng(0)
    img = torch.zeros(B, 2, 3, H, H)  # (B, frame stack, C, H, W)
    pts = torch.zeros(B, 1, 2)
    for b in range(B):
        x, y = rng.integers(12, H - 12, 2)
        img[b, :, :, y, x] = 1.0
        pts[b, 0] = torch.tensor([(x + 0.5) / H, (y + 0.5) / H])
    return img, pts


def _where(img):
    ys, xs = torch.nonzero(img[0] > 0.5, as_tuple=True)  # channel 0 of the first frame
    return xs.float().mean() + 0.5, ys.float().mean() + 0.5


def test_shift_moves_flows_with_image_both_signs():
    img, pts = _dots()
    H = img.shape[-1]
    shift = torch.tensor([[3, -5], [-8, 2], [0, 7], [5, 5], [-1, -1], [8, -8]])
    out, (moved,) = random_shift(img, [pts], shift)
    for b in range(len(img)):
        x, y = _where(out[b, 0])
        assert abs(x - moved[b, 0, 0] * H) < 1e-4 and abs(y - moved[b, 0, 1] * H) < 1e-4
        # and the dot really moved by the requested amount in the stated direction
        x0, y0 = _where(img[b, 0])
        assert (x - x0, y - y0) == (float(shift[b, 0]), float(shift[b, 1]))
    torch.testing.assert_close(out[:, 0], out[:, 1])  # frames of a sample share the shift


def test_full_augment_keeps_points_on_content():
    img, pts = _dots(B=32)
    H = img.shape[-1]
    out, (moved,) = augment(img, [pts], AugmentConfig(aug_prob=1.0, aug_shift=8, aug_jitter=0.0), torch.Generator().manual_seed(0))
    shifted = 0
    for b in range(len(img)):
        x, y = _where(out[b, 0])
        assert abs(x - moved[b, 0, 0] * H) < 1e-4 and abs(y - moved[b, 0, 1] * H) < 1e-4
        shifted += not torch.equal(moved[b], pts[b])
    assert shifted > 20  # most samples actually moved


def test_probability_zero_is_identity_and_jitter_bounded():
    img, pts = _dots()
    out, (moved,) = augment(img, [pts], AugmentConfig(aug_prob=0.0))
    torch.testing.assert_close(out, img)
    torch.testing.assert_close(moved, pts)
    x = torch.rand(4, 3, 8, 8)
    y = colour_jitter(x, torch.tensor([[1.3, 0.7, 1.2]] * 4))
    assert y.min() >= 0 and y.max() <= 1 and not torch.allclose(x, y)


def test_flow_noise_leaves_query_points_and_has_the_requested_spread():
    from hinflow.train.pretrain import augment_policy_batch
    from hinflow.data.augment import AugmentConfig, flow_noise

    flows = torch.rand(64, 2, 9, 32, 2)
    noisy = flow_noise(flows, 4.0, torch.Generator().manual_seed(0))
    torch.testing.assert_close(noisy[:, :, 0], flows[:, :, 0])
    std = (noisy[:, :, 1:] - flows[:, :, 1:]).std().item()
    assert abs(std - 4.0 / 128) < 0.002
    assert flow_noise(flows, 0.0) is flows
    batch = {"images": torch.zeros(64, 2, 2, 3, 16, 16, dtype=torch.uint8), "flows": flows}
    off = augment_policy_batch(batch, AugmentConfig(augment=False, flow_noise_px=4.0), torch.Generator())
    torch.testing.assert_close(off["flows"], flows)


def test_colour_jitter_equals_the_three_steps_applied_one_by_one():
    """The fused channel mix is brightness, then contrast about the frame's mean, then saturation about grey."""
    x = torch.rand(5, 2, 3, 8, 8)
    f = 1 + (torch.rand(5, 3) * 2 - 1) * 0.3
    shape = (5, 1, 1, 1, 1)
    ref = x * f[:, 0].reshape(shape)
    mean = ref.mean(dim=(-1, -2, -3), keepdim=True)
    ref = (ref - mean) * f[:, 1].reshape(shape) + mean
    grey = 0.299 * ref[..., 0:1, :, :] + 0.587 * ref[..., 1:2, :, :] + 0.114 * ref[..., 2:3, :, :]
    ref = ((ref - grey) * f[:, 2].reshape(shape) + grey).clamp(0, 1)
    torch.testing.assert_close(colour_jitter(x, f), ref, rtol=0, atol=1e-6)


def test_flow_drift_is_one_ramp_per_sample_and_view_shared_by_its_points():
    from hinflow.data.augment import flow_drift
    from hinflow.train.pretrain import augment_policy_batch

    flows = torch.rand(2000, 2, 9, 32, 2)
    out = flow_drift(flows, 4.0, torch.Generator().manual_seed(0))
    delta = out - flows
    torch.testing.assert_close(delta[:, :, 0], torch.zeros_like(delta[:, :, 0]))  # query points stay
    torch.testing.assert_close(delta, delta[:, :, :, :1].expand_as(delta))  # every point of a view moves alike
    torch.testing.assert_close(delta[:, :, 4], delta[:, :, 8] / 2)  # a ramp: half way at half the steps
    assert not torch.allclose(delta[:, 0], delta[:, 1])  # the views drift apart
    assert abs(delta[:, :, -1, 0].std().item() - 4.0 / 128) < 0.002  # the requested spread at the last step
    assert flow_drift(flows, 0.0) is flows
    batch = {"images": torch.zeros(8, 2, 2, 3, 16, 16, dtype=torch.uint8), "flows": flows[:8]}
    off = augment_policy_batch(batch, AugmentConfig(augment=False, flow_drift_px=4.0), torch.Generator())
    torch.testing.assert_close(off["flows"], flows[:8])
