"""The tiny end-to-end run's weights as one hash: a change meant to alter no behaviour must keep it.

Runs `hinflow run --preset tiny --method hinflow` (one thread, fp32) into a fresh folder and hashes every tensor
of the planner, the pretrained policy and the online policy, in key order.

Usage: python benchmarks/tiny_run_weights.py [--keep DIR] -> benchmarks/results/tiny_run_weights.json
"""
from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
from pathlib import Path

from _common import write
from hinflow.runlog import load_data

FILES = {"planner": ("planner/place-sphere/planner.pt", "state_dict"),
         "pretrained_policy": ("runs/place-sphere/hinflow_seed0/pretrain/policy.pt", "state_dict"),
         "online_policy": ("runs/place-sphere/hinflow_seed0/online/policy.pt", "state_dict")}


def tensor_hash(state: dict) -> str:
    h = hashlib.sha256()
    for k in sorted(state):
        h.update(k.encode())
        h.update(state[k].detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--keep", type=Path, help="run into this (new) folder and keep it")
    args = ap.parse_args()
    root = args.keep or Path(tempfile.mkdtemp(prefix="tiny-run-"))
    cmd = [sys.executable, "-m", "hinflow.cli", "run", "--task", "maniskill/place-sphere", "--method", "hinflow",
           "--preset", "tiny", "--root", str(root), "--threads", "1", "--precision", "fp32", "--collect-workers", "1",
           "--eval-workers", "0"]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    hashes = {name: tensor_hash(load_data(root / rel)[key]) for name, (rel, key) in FILES.items()}
    write("tiny_run_weights", {"run": " ".join(["hinflow", *cmd[3:]]), "sha256": hashes})


if __name__ == "__main__":
    main()
