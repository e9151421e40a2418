"""The one observation format every backend produces, and the checks shared by all backends.

Observation (numpy, no batch dimension), for each view in VIEWS ("third" = third-person, "wrist"):
  rgb[view]    (H, W, 3) uint8
  depth[view]  (H, W) float32, metres along the camera z axis; 0 where nothing was hit
  seg[view]    (H, W) int32 segmentation id (index into `body_names`)
  cams[view]   {"K": (3, 3) intrinsics in pixels, "E": (3, 4) world->camera, OpenCV convention}
  proprio      (P,) float32
  body_poses   (num_ids, 4, 4) float32 body->world pose of every segmentation id (identity for background)
  tcp_pos, gripper_opening   (ManiSkill) TCP position (3,) and finger opening (m), for diagnosis whatever the
               proprio holds
Pixel convention everywhere: pixel (i, j) covers [j, j+1) x [i, i+1); its centre is (u, v) = (j + 0.5, i + 0.5).

Rewards are withheld (always 0.0): HinFlow learns without reward. `info["success"]` exists for evaluation only.
"""
from __future__ import annotations

from hinflow.errors import HinflowError

VIEWS = ("third", "wrist")
VALID_IMAGE_SIZES = tuple(range(32, 257, 16))


class EnvConfigError(HinflowError, ValueError):
    pass


def check_image_size(size: int) -> int:
    if size not in VALID_IMAGE_SIZES:
        raise EnvConfigError(
            f"image size {size!r} is not supported; valid sizes (square, pixels): "
            + ", ".join(map(str, VALID_IMAGE_SIZES))
        )
    return int(size)
