"""How right are Online VPT's pseudo-labels? Its inverse dynamics model (IDM) against the expert's actions.

Online VPT's IDM labels every video step with the action it infers from frames (t, t+1); its policy then learns
from those labels. The videos carry no actions, so the labels' error is read on action-labelled demos instead:
the demos the IDM was trained on (its training error) and demos it never saw (collected with other env seeds:
what its labels of unseen episodes are worth). Per folder: the mean squared error of every action dimension,
the same for the best constant guess (the folder's mean action: an IDM no better than that has learnt nothing
from the frames), and how often the gripper command's sign (close < 0 < open) agrees with the expert's.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hinflow.data.datasets import load_episodes
from hinflow.diagnose.output import check_out, write_result
from hinflow.errors import HinflowError
from hinflow.options import MaybePath


@dataclass
class IdmErrorConfig:
    idms: tuple[Path, ...]  # Online VPT run folders (holding idm.pt, or online/idm.pt) or their idm.pt
    demos: tuple[Path, ...]  # action-labelled demo folders (e.g. the IDM's own demos and held-out ones)
    out: MaybePath = None  # JSON file to write (default: print only)


def idm_file(path: Path) -> Path:
    """The IDM checkpoint given a run folder, its parent or the file."""
    for f in (path, path / "idm.pt", path / "online" / "idm.pt"):
        if f.is_file():
            return f
    raise HinflowError(f"{path}: no idm.pt (give an Online VPT run folder or its idm.pt)")


def load_idm(path: Path):
    from hinflow.policy.checkpoint import load_policy

    return load_policy(idm_file(path), "idm")[0]


def label_errors(pred: np.ndarray, true: np.ndarray) -> dict:
    """Errors of predicted actions (N, A) against the expert's (N, A); the last dimension is the gripper."""
    const = true.mean(0, keepdims=True)
    return {"transitions": int(len(true)),
            "mse": float(((pred - true) ** 2).mean()),
            "mse_per_dim": ((pred - true) ** 2).mean(0).round(6).tolist(),
            "mse_best_constant": float(((const - true) ** 2).mean()),
            "mse_best_constant_per_dim": ((const - true) ** 2).mean(0).round(6).tolist(),
            "gripper_sign_agreement": float((np.sign(pred[:, -1]) == np.sign(true[:, -1])).mean()),
            "gripper_close_share_expert": float((true[:, -1] < 0).mean()),
            "gripper_close_share_idm": float((pred[:, -1] < 0).mean())}


def idm_error(cfg: IdmErrorConfig) -> dict:
    if not cfg.idms or not cfg.demos:
        raise HinflowError("give at least one IDM (--idms) and one demo folder (--demos)")
    check_out(cfg.out)
    from hinflow.train.online_vpt import pseudo_label

    idms = {str(idm_file(p)): load_idm(p) for p in cfg.idms}  # every path checked before any work
    loaded = {}  # (folder, image size) -> episodes; each folder is read once per input size the IDMs take

    def demos_at(folder: Path, size: int) -> list:
        if (folder, size) not in loaded:
            loaded[folder, size] = load_episodes(folder, size)
        return loaded[folder, size]

    first_size = next(iter(idms.values())).cfg.image_size
    for folder in cfg.demos:  # every folder checked before any IDM runs
        demos = demos_at(folder, first_size)
        if not demos or any(ep.actions is None for ep in demos):
            raise HinflowError(f"{folder}: no action-labelled demos (the probe compares against the expert's actions)")
    results = {}
    for name, idm in idms.items():
        results[name] = {}
        for folder in cfg.demos:
            demos = demos_at(folder, idm.cfg.image_size)
            # labelled as the videos are: at the IDM's input size, clipped to the action range
            pred = np.concatenate([ep.actions for ep in pseudo_label(idm, demos)])
            true = np.concatenate([ep.actions for ep in demos]).astype(np.float32)
            results[name][str(folder)] = {"episodes": len(demos), "seeds": sorted(int(ep.seed) for ep in demos),
                                          **label_errors(pred, true)}
    return write_result(cfg.out, "idm_error", {"idms": results})
