"""Flow overlays a person can look at: points with short tails, per-group colours, hollow when occluded."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import cv2
import imageio.v2 as imageio
import numpy as np

# Tab10-like, readable on the wooden table and grey robot.
PALETTE = np.array(
    [[255, 80, 80], [80, 200, 255], [255, 220, 40], [120, 255, 120], [230, 120, 255], [255, 150, 50]], np.uint8
)


def group_colours(counts: Sequence[int], n_points: int) -> np.ndarray:
    """(n_points, 3): one colour per consecutive group of points; points no group names (an imported video's
    tracker-chosen points carry no groups) share the next colour."""
    counts = [*counts, max(n_points - sum(counts), 0)]
    return np.concatenate([np.repeat(PALETTE[i % len(PALETTE)][None], n, 0) for i, n in enumerate(counts)])[:n_points]


def draw_flows(image: np.ndarray, tracks: np.ndarray, visible: np.ndarray, colours: np.ndarray, scale: int = 4) -> np.ndarray:
    """Draw each point's path `tracks` (L, N, 2) (pixels of `image`; last entry = current position).

    Tails fade from dark to the point's colour; the head is a filled dot if visible, a ring if occluded.
    """
    h, w = image.shape[:2]
    out = cv2.resize(image, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)
    pts = (np.asarray(tracks, np.float64) * scale).round().astype(np.int32)
    L = len(pts)
    for n in range(pts.shape[1]):
        colour = colours[n].astype(int)
        for k in range(1, L):
            a = 0.3 + 0.7 * k / max(L - 1, 1)
            cv2.line(out, tuple(pts[k - 1, n]), tuple(pts[k, n]), tuple(int(c * a) for c in colour), max(1, scale // 2), cv2.LINE_AA)
        head = tuple(pts[-1, n])
        if visible[-1, n]:
            cv2.circle(out, head, scale + 1, tuple(int(c) for c in colour), -1, cv2.LINE_AA)
        else:
            cv2.circle(out, head, scale + 1, tuple(int(c) for c in colour), 1, cv2.LINE_AA)
    return out


def label(image: np.ndarray, text: str) -> np.ndarray:
    out = image.copy()
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def chunked_overlay_frames(rgb: np.ndarray, tracks: np.ndarray, visible: np.ndarray, colours: np.ndarray,
                           every: int, tail: int = 6, scale: int = 4) -> list[np.ndarray]:
    """Frames of a video whose query points are re-sampled every `every` steps.

    rgb (T, H, W, 3); tracks (T, H+1, N, 2) and visible (T, H+1, N) hold, for each frame t, the tracks of the
    points queried at t (as datasets store them). Frame t shows the points queried at t0 = t - t % every,
    with the last `tail` positions of their paths.
    """
    frames = []
    for t in range(len(rgb)):
        t0 = t - t % every
        k = t - t0
        lo = max(0, k - tail)
        frames.append(draw_flows(rgb[t], tracks[t0, lo : k + 1], visible[t0, lo : k + 1], colours, scale))
    return frames


def side_by_side_overlays(views: dict, every: int) -> list[np.ndarray]:
    """Frames with every view's flows drawn, views side by side.

    views: {name: (rgb (T, H, W, 3), tracks (T, H_f + 1, N, 2) pixels, visible (T, H_f + 1, N), group counts)}.
    """
    per_view = []
    for name, (rgb, tracks, visible, counts) in views.items():
        frames = chunked_overlay_frames(rgb, tracks, visible, group_colours(counts, tracks.shape[2]), every)
        per_view.append([label(f, f"{name}  t={t}") for t, f in enumerate(frames)])
    return [np.concatenate(fs, axis=1) for fs in zip(*per_view)]


def write_video(path: str | Path, frames: Sequence[np.ndarray], fps: int = 10) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial" + path.suffix)
    with imageio.get_writer(tmp, fps=fps, codec="libx264", quality=8, macro_block_size=1) as w:
        for f in frames:
            w.append_data(f)
    tmp.replace(path)
    return path


def write_strip(path: str | Path, frames: Sequence[np.ndarray], n: int = 6) -> Path:
    """A PNG of `n` evenly spaced frames side by side."""
    idx = np.linspace(0, len(frames) - 1, n).round().astype(int)
    strip = np.concatenate([frames[i] for i in idx], axis=1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    imageio.imwrite(path, strip)
    return path
