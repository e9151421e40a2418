"""Pyramidal Lucas-Kanade point tracking (OpenCV) for videos without simulator state.

Each query set is tracked frame to frame from its query frame. A point is visible while tracking its new
position back to the previous frame lands within `fb_threshold` pixels of where it started (forward-backward
consistency) and it stays inside the image. A point that fails is not dropped: it goes on from where the flow
puts it (held once it leaves the image), invisible, and is seen again where the check passes with the stricter
`relock_threshold` and a grey patch around it still looks as it did at its query (mean difference below
`relock_patch_diff` levels), so it is near its place, not stale, when it comes back. All chains that sit on the
same frame are tracked in one OpenCV call, so an episode labelled at every step costs two calls per frame and
direction, not two per frame, step and query.
"""
from __future__ import annotations

import cv2
import numpy as np

from hinflow.tracking.base import Clip, TrackerInputError
from hinflow.tracking.geometry import pixel_index


PATCH = 9  # pixels on a side of the grey patch a lost point is compared by before it counts as seen again


class LucasKanadeTracker:
    name = "lk"

    def __init__(self, win_size: int = 21, levels: int = 3, fb_threshold: float = 2.0, relock_threshold: float = 0.5,
                 relock_patch_diff: float = 10.0, max_iter: int = 30, eps: float = 0.01, keep_lost: bool = True):
        # Chosen on recorded PlaceSphere episodes against ground truth (benchmarks/trackers.py measures these
        # beside dropping lost points for good and relocking them unchecked; docs/trackers.md has the table)
        self.win_size = win_size
        self.levels = levels
        self.fb_threshold = fb_threshold  # a visible point stays visible while its forward-backward error is below
        self.relock_threshold = relock_threshold  # a lost point is seen again only below this stricter one,
        self.relock_patch_diff = relock_patch_diff  # and where it looks as it did at its query (mean |grey| diff)
        self.criteria = (3, max_iter, eps)  # cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS
        self.keep_lost = keep_lost

    def _flow(self, a: np.ndarray, b: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.ascontiguousarray(pts, np.float32).reshape(-1, 1, 2)
        new, status, _ = cv2.calcOpticalFlowPyrLK(a, b, p, None, winSize=(self.win_size, self.win_size),
                                                  maxLevel=self.levels, criteria=self.criteria)
        return new.reshape(-1, 2), status.reshape(-1).astype(bool)

    @staticmethod
    def _patches(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
        """(len(pts), P, P) float32 grey patches centred on OpenCV-convention points (sub-pixel)."""
        return np.stack([cv2.getRectSubPix(img, (PATCH, PATCH), (float(x), float(y))) for x, y in pts.reshape(-1, 2)])

    def _chains(self, gray: np.ndarray, t0: np.ndarray, queries: np.ndarray, steps: int):
        """Track forward `steps` frames from each t0: positions (Q, steps+1, N, 2), visible (Q, steps+1, N)."""
        T, H, W = gray.shape
        Q, N, _ = queries.shape
        pos = np.zeros((Q, steps + 1, N, 2), np.float64)
        alive = np.zeros((Q, steps + 1, N), bool)
        pos[:, 0] = queries
        alive[:, 0] = pixel_index(queries, H, W)[2]
        looks: dict[tuple[int, int], np.ndarray] = {}
        for f in range(T - 1):
            s = f - t0
            q = np.nonzero((s >= 0) & (s < steps))[0]
            if len(q) == 0:
                continue
            s = s[q]
            # OpenCV's pixel centres are integers; ours are at +0.5.
            start = pos[q, s].reshape(-1, 2) - 0.5
            fwd, ok_f = self._flow(gray[f], gray[f + 1], start)
            back, ok_b = self._flow(gray[f + 1], gray[f], fwd)
            fb = np.where(ok_f & ok_b, np.linalg.norm(back - start, axis=-1), np.inf).reshape(len(q), N)
            fwd = fwd.astype(np.float64).reshape(len(q), N, 2) + 0.5
            inside = pixel_index(fwd, H, W)[2]
            was = alive[q, s]
            ok = inside & np.where(was, fb < self.fb_threshold, self.keep_lost & (fb < self.relock_threshold))
            for j, n in zip(*np.nonzero(ok & ~was)):  # a point seen again must look as it did when queried
                c = q[j]
                if (c, n) not in looks:  # its look at the query, cut once however often it is a candidate
                    looks[c, n] = self._patches(gray[t0[c]], queries[c, n] - 0.5)
                now = self._patches(gray[f + 1], fwd[j, n] - 0.5)
                ok[j, n] = np.abs(now - looks[c, n]).mean() < self.relock_patch_diff
            # a lost point goes on from where the flow puts it (held once it leaves the image or the flow fails),
            # so it is near its place when it is seen again, not where it was lost
            moved = (ok | (self.keep_lost & np.isfinite(fb))) & inside
            pos[q, s + 1] = np.where(moved[..., None], fwd, pos[q, s])
            alive[q, s + 1] = ok
        for s in range(steps):  # past the clip's end the scene holds still
            held = t0 + s >= T - 1
            pos[held, s + 1] = pos[held, s]
            alive[held, s + 1] = alive[held, s]
        return pos, alive

    def track(self, clip: Clip, t0: np.ndarray, queries: np.ndarray, horizon: int,
              offsets: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        rgb = np.asarray(clip.rgb)
        if rgb.ndim != 4 or rgb.shape[-1] != 3 or rgb.dtype != np.uint8:
            raise TrackerInputError(f"the Lucas-Kanade tracker needs (T, H, W, 3) uint8 video, got {rgb.shape} {rgb.dtype}")
        gray = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in rgb])
        t0 = np.asarray(t0, np.int64)
        queries = np.asarray(queries, np.float64)
        offsets = np.arange(horizon + 1) if offsets is None else np.asarray(offsets, np.int64)
        T = len(gray)
        Q, N, _ = queries.shape
        out = np.zeros((Q, len(offsets), N, 2))
        vis = np.zeros((Q, len(offsets), N), bool)
        fwd_steps, back_steps = max(int(offsets.max()), 0), max(int(-offsets.min()), 0)
        if fwd_steps or (offsets == 0).any():
            pos, alive = self._chains(gray, t0, queries, fwd_steps)
            for k, o in enumerate(offsets):
                if o >= 0:
                    out[:, k], vis[:, k] = pos[:, o], alive[:, o]
        if back_steps:  # looking back = tracking forward through the reversed clip
            pos, alive = self._chains(gray[::-1].copy(), T - 1 - t0, queries, back_steps)
            for k, o in enumerate(offsets):
                if o < 0:
                    out[:, k], vis[:, k] = pos[:, -o], alive[:, -o]
        return out, vis

