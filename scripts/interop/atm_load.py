"""Read every index of an ATM task folder with ATM's own datasets, as its training scripts build them
(engine/train_track_transformer.py, engine/train_bc.py, with the dataset_cfg and aug_prob of its two configs).
ATM is not on the package index: pass a checkout of Large-Trajectory-Model/ATM. Prints one JSON object.

    PYTHONPATH=.venv/interop:ATM_CHECKOUT python scripts/interop/atm_load.py --folder ATM_EXPORT/train
"""
import _real_readers  # noqa: F401  (first: makes torchvision importable)

import argparse
import json
import subprocess
from pathlib import Path

import numpy as np
import torch
from atm.dataloader import ATMPretrainDataset, BCDataset

TRACK_CFG = dict(img_size=128, frame_stack=1, num_track_ts=16, num_track_ids=32, cache_all=True, cache_image=False)
BC_CFG = dict(img_size=128, frame_stack=10, num_track_ts=16, num_track_ids=32, track_obs_fs=1, augment_track=False,
              extra_state_keys=["joint_states", "gripper_states"], cache_all=True, cache_image=True)
AUG_PROB = 0.9  # both configs' training setting


def walk(dataset) -> dict:
    raised = []
    for i in range(len(dataset)):
        try:
            dataset[i]
        except Exception as e:  # noqa: BLE001  (what ATM's own code raises is the result)
            raised.append(f"index {i}: {type(e).__name__}: {e}")
    return {"indices": len(dataset), "raised_count": len(raised), "raised": raised[:10]}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--folder", required=True)
    args = ap.parse_args()
    np.random.seed(0)
    torch.manual_seed(0)
    import atm.dataloader
    src = Path(atm.dataloader.__file__).resolve().parents[2]  # atm/ itself is a namespace package
    try:
        rev = subprocess.check_output(["git", "-C", str(src), "rev-parse", "--short", "HEAD"], text=True).strip()
    except (OSError, subprocess.CalledProcessError):
        rev = "unknown"
    print(json.dumps({"reader": "ATM atm.dataloader.ATMPretrainDataset and BCDataset", "atm_git": rev,
                      "track_transformer": {**walk(ATMPretrainDataset(dataset_dir=args.folder, **TRACK_CFG,
                                                                      aug_prob=AUG_PROB)), "dataset_cfg": TRACK_CFG},
                      "bc": {**walk(BCDataset(dataset_dir=args.folder, **BC_CFG, aug_prob=AUG_PROB)),
                             "dataset_cfg": BC_CFG}}))


if __name__ == "__main__":
    main()
