"""Oracle flows bent the ways a learned planner errs, to measure which errors the online loop cannot absorb.

    perturbed:<kind>:<size>:oracle

- `lag:K`: the plan is K steps late: nothing moves for its first K steps, then the oracle's first H - K steps.
- `bias:PX`: one offset (dx, dy) ~ N(0, PX) per view and plan, shared by every point of it, displacing future step
  i by i / H of it (the paper's flow noise, but one draw for all points instead of one per point).
- `walk:PX`: noise accumulated along each track: every step adds its own N(0, PX) offset to each point, so the
  error grows as the square root of the step.
- `held:PX`: the `bias` offset drawn once per view at an episode's first plan and kept for all its plans: the same
  error plan after plan, as a learned planner errs on the states it gets wrong.
- `blur:W` (0 <= W <= 1): where the expert's gripper command changes within the plan (a grasp or release ahead),
  the plan is (1 - W) x the oracle's + W x the plan of the expert holding its first gripper command (the act and
  hold continuations averaged, as a planner unsure of when the event comes); plans with no event ahead unchanged.
  Bends the oracle only (it replays the expert).

Pixels are at 128 px, as the paper's flow noise. Draws come from the acting agent's generator (passed with each
plan), so an evaluation episode still depends only on its seed. (The paper's own perturbation is
`--flow-noise`, which applies to any planner.)
"""
from __future__ import annotations

import numpy as np

from hinflow.errors import HinflowError

PREFIX = "perturbed:"
KINDS = ("lag", "bias", "walk", "held", "blur")
STATEFUL = ("held", "blur")  # drawn per episode, or replayed from the simulator: PerturbedPlanner, not perturb


def is_perturbed(planner) -> bool:
    return planner is not None and str(planner).startswith(PREFIX)


def parse_perturbed(spec: str) -> tuple[str, float, str]:
    """"perturbed:KIND:SIZE:INNER" -> (kind, size, inner planner spec); one line naming what is wrong otherwise."""
    parts = str(spec).split(":", 3)
    try:
        kind, size, inner = parts[1], float(parts[2]), parts[3]
    except (IndexError, ValueError):
        kind, size, inner = "", -1.0, ""
    if (kind not in KINDS or not size >= 0 or not inner or (kind == "lag" and size != int(size))
            or (kind == "blur" and size > 1)):
        raise HinflowError(f"planner {spec!r}: expected perturbed:<{'|'.join(KINDS)}>:<size: steps for lag, a "
                           f"weight in [0, 1] for blur, px otherwise>:<planner, e.g. oracle>")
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
        return with_bias(plan, bias_offset(V, size, rng))
    if kind == "walk":
        return (plan + np.cumsum(rng.normal(0, size / 128, (V, H, N, 2)), axis=1)).astype(np.float32)
    raise HinflowError(f"flow perturbation {kind!r} is not a function of one plan: expected one of "
                       f"{', '.join(k for k in KINDS if k not in STATEFUL)}")


def bias_offset(views: int, size: float, rng: np.random.Generator) -> np.ndarray:
    """One offset (dx, dy) ~ N(0, size px at 128 px) per view, (V, 1, 1, 2) in [0, 1] units."""
    return rng.normal(0, size / 128, (views, 1, 1, 2))


def with_bias(plan: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """A plan (V, H, N, 2) whose future step i is displaced by i / H of the view's offset (V, 1, 1, 2)."""
    H = plan.shape[1]
    return (plan + (np.arange(1, H + 1) / H)[None, :, None, None] * offset).astype(np.float32)


def event_ahead(gripper: np.ndarray | None) -> bool:
    """Whether a plan's gripper commands (H,) change sign within it (None: no expert, no event)."""
    return gripper is not None and bool(np.any(np.sign(gripper) != np.sign(gripper[0])))


class PerturbedPlanner:
    """A planner read from the simulator (oracle or hybrid) whose plans are bent by `perturb`. The agent passes
    its generator with each plan (`uses_rng`)."""

    is_oracle = True
    uses_rng = True

    def __init__(self, inner, kind: str, size: float):
        if not getattr(inner, "is_oracle", False):
            raise HinflowError("perturbed flows bend a planner read from the simulator (oracle or hybrid)")
        if kind == "blur" and not hasattr(inner, "plan_holding"):
            raise HinflowError("perturbed:blur replays the expert holding its gripper: it bends the oracle only")
        self.inner, self.kind, self.size = inner, kind, size
        self.offset = None  # held: this episode's offset
        if kind == "blur":  # plans with a gripper event ahead, so bent, counted beside the oracle's own
            self.inner.stats["blurred"] = 0

    @property
    def stats(self) -> dict:
        return self.inner.stats  # the live dict: evaluations count an episode's plans by its change

    def predict_from_obs(self, obs: dict, points: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        plan = self.inner.predict_from_obs(obs, points)
        if rng is None and self.kind not in ("lag", "blur"):
            raise HinflowError("perturbed flows draw from the acting agent's generator: pass rng")
        if self.kind == "held":
            if self.offset is None or self.inner.env.elapsed_steps == 0:  # a new episode draws its own
                self.offset = bias_offset(len(plan), self.size, rng)
            return with_bias(plan, self.offset)
        if self.kind == "blur":
            if not event_ahead(self.inner.last_gripper):
                return plan
            self.stats["blurred"] += 1
            hold = self.inner.plan_holding(obs, points)
            return ((1 - self.size) * plan + self.size * hold).astype(np.float32)
        return perturb(plan, points, self.kind, self.size, rng)

    def to(self, device) -> "PerturbedPlanner":
        self.inner.to(device)
        return self

    def eval(self) -> "PerturbedPlanner":
        return self

    def close(self) -> None:
        self.inner.close()
