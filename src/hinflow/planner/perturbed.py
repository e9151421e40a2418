"""Oracle flows bent the ways a learned planner errs, to measure which errors the online loop cannot absorb.

    perturbed:<kind>:<size>:oracle

- `lag:K`: the plan is K steps late: nothing moves for its first K steps, then the oracle's first H - K steps.
- `bias:PX`: one offset (dx, dy) ~ N(0, PX) per view and plan, shared by every point of it, displacing future step
  i by i / H of it (the paper's flow noise, but one draw for all points instead of one per point).
- `walk:PX`: noise accumulated along each track: every step adds its own N(0, PX) offset to each point, so the
  error grows as the square root of the step.

Pixels are at 128 px, as the paper's flow noise. Draws come from the acting agent's generator (passed with each
plan), so an evaluation episode still depends only on its seed. (The paper's own perturbation is
`--flow-noise`, which applies to any planner.)
"""
from __future__ import annotations

import numpy as np

from hinflow.errors import HinflowError

PREFIX = "perturbed:"
KINDS = ("lag", "bias", "walk")


def is_perturbed(planner) -> bool:
    return planner is not None and str(planner).startswith(PREFIX)


def parse_perturbed(spec: str) -> tuple[str, float, str]:
    """"perturbed:KIND:SIZE:INNER" -> (kind, size, inner planner spec); one line naming what is wrong otherwise."""
    parts = str(spec).split(":", 3)
    try:
        kind, size, inner = parts[1], float(parts[2]), parts[3]
    except (IndexError, ValueError):
        kind, size, inner = "", -1.0, ""
    if kind not in KINDS or not size >= 0 or not inner or (kind == "lag" and size != int(size)):
        raise HinflowError(f"planner {spec!r}: expected perturbed:<{'|'.join(KINDS)}>:<size: steps for lag, px "
                           f"otherwise>:<planner, e.g. oracle>")
    return kind, size, inner


def perturbed_spec(kind: str, size: float, inner: str) -> str:
    return f"{PREFIX}{kind}:{size:g}:{inner}"


def perturb(plan: np.ndarray, points: np.ndarray, kind: str, size: float, rng: np.random.Generator) -> np.ndarray:
    """A plan (V, H, N, 2) in [0, 1] of the query points (V, N, 2) bent by one of KINDS (size in steps for lag, in
    px at 128 px otherwise)."""
    V, H, N, _ = plan.shape
    if kind == "lag":
        k = min(int(size), H)
        return np.concatenate([np.repeat(points[:, None], k, 1), plan[:, : H - k]], 1).astype(np.float32)
    if kind == "bias":
        offset = rng.normal(0, size / 128, (V, 1, 1, 2))
        return (plan + (np.arange(1, H + 1) / H)[None, :, None, None] * offset).astype(np.float32)
    if kind == "walk":
        return (plan + np.cumsum(rng.normal(0, size / 128, (V, H, N, 2)), axis=1)).astype(np.float32)
    raise HinflowError(f"unknown flow perturbation {kind!r}: expected one of {', '.join(KINDS)}")


class PerturbedPlanner:
    """A planner read from the simulator (oracle or hybrid) whose plans are bent by `perturb`. The agent passes
    its generator with each plan (`uses_rng`)."""

    is_oracle = True
    uses_rng = True

    def __init__(self, inner, kind: str, size: float):
        if not getattr(inner, "is_oracle", False):
            raise HinflowError("perturbed flows bend a planner read from the simulator (oracle or hybrid)")
        self.inner, self.kind, self.size = inner, kind, size

    @property
    def stats(self) -> dict:
        return self.inner.stats

    def predict_from_obs(self, obs: dict, points: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        plan = self.inner.predict_from_obs(obs, points)
        if rng is None and self.kind != "lag":
            raise HinflowError("perturbed flows draw from the acting agent's generator: pass rng")
        return perturb(plan, points, self.kind, self.size, rng)

    def to(self, device) -> "PerturbedPlanner":
        self.inner.to(device)
        return self

    def eval(self) -> "PerturbedPlanner":
        return self

    def close(self) -> None:
        self.inner.close()
