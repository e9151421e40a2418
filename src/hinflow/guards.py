"""Non-finite numbers stop training where they appear, instead of surfacing later as a NaN model."""
from __future__ import annotations

import torch

from hinflow.errors import HinflowError


class NonFiniteError(HinflowError):
    pass


def check_loss(loss: torch.Tensor, update: int, what: str) -> None:
    """Raise before the optimizer step, so the weights stay those of the last finite update."""
    if not torch.isfinite(loss.detach()).all():
        raise NonFiniteError(f"{what}: the loss is {loss.detach().float().item()} at update {update}; stopped before "
                             f"applying it (no checkpoint with these weights is written). Check the data for "
                             f"extreme values, or lower the learning rate")


def first_non_finite(obj, prefix: str = "") -> str | None:
    """The key path of the first tensor in a (nested) checkpoint payload holding a NaN or an infinity, if any."""
    if isinstance(obj, torch.Tensor):
        return (prefix or "tensor") if obj.is_floating_point() and not torch.isfinite(obj).all() else None
    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, (list, tuple)):
        items = enumerate(obj)
    else:
        return None
    for k, v in items:
        found = first_non_finite(v, f"{prefix}.{k}" if prefix else str(k))
        if found:
            return found
    return None
