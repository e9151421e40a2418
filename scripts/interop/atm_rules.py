"""Every index of an ATM task folder read by ATM's own reading rules (Large-Trajectory-Model/ATM at b1f2117,
atm/dataloader/base_dataset.py, track_dataloader.py, bc_dataloader.py, atm/utils/flow_utils.py), transcribed:
ATM's package is not on the package index, and its dataloader module imports robomimic. With the parameters of
its configs (conf/train_track_transformer/libero_track_transformer.yaml: frame_stack 1, num_track_ts 16,
num_track_ids 32; conf/train_bc/libero_vilt.yaml: frame_stack 10, extra_state_keys joint_states, gripper_states).

    python scripts/interop/atm_rules.py FOLDER  -> one JSON line: indices walked, and any that raised
"""
import json
import os
import re
import sys
from pathlib import Path

import h5py
import numpy as np


def atm_walk(folder: Path, num_track_ts=16, num_track_ids=32, bc_frame_stack=10, extra_state_keys=()) -> dict:
    """Every index of ATM's two datasets over `folder`, by their reading rules: ATMPretrainDataset
    (atm/dataloader/track_dataloader.py: two indices per step, one per view; tracks and vis padded with the last
    step by frame_stack + num_track_ts, the window at each step, then sample_tracks_visible_first, which draws
    among the points visible at the window's first step: torch.randint(0, n) raises for n = 0) and BCDataset
    (bc_dataloader.py: one index per step, windows for frame_stack steps, extra_states[k][t:t + frame_stack]).
    Returns how many indices each walked and the messages of any that raised."""
    import torch

    def natural(p):
        return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", os.path.basename(p))]

    walked = {"pretrain": 0, "bc": 0, "raised": []}
    for fn in sorted((str(p) for p in Path(folder).glob("*.hdf5")), key=natural):
        with h5py.File(fn, "r") as f:
            root = f["root"]
            views = sorted(k for k in root if k not in ("actions", "task_emb_bert", "extra_states"))
            T = root[views[0]]["video"][0].shape[0]
            # process_demo pads every array with its last step by frame_stack + num_track_ts (BC's is the longer)
            pad = bc_frame_stack + num_track_ts

            def padded(x):
                x = np.array(x)
                return torch.Tensor(np.concatenate([x, np.repeat(x[-1:], pad, 0)]))

            extra = {k: padded(root["extra_states"][k]) for k in extra_state_keys}
            data = {v: (padded(root[v]["tracks"][0]), padded(root[v]["vis"][0])) for v in views}
        for index in range(2 * T):
            view, t = views[index % 2], index // 2
            tracks, vis = data[view][0][t:t + num_track_ts], data[view][1][t:t + num_track_ts]
            try:
                vis_idx = torch.where(vis[0] > 0)[0]
                idx = torch.randint(0, len(vis_idx), (num_track_ids,))
                assert tracks[:, vis_idx[idx]].shape == (num_track_ts, num_track_ids, 2)
            except RuntimeError as e:
                walked["raised"].append(f"{os.path.basename(fn)} {view} step {t}: {e}")
            walked["pretrain"] += 1
        for t in range(T):
            for v in views:
                windows = torch.stack([data[v][0][s:s + num_track_ts] for s in range(t, t + bc_frame_stack)])
                assert windows.shape[1:] == (num_track_ts, data[v][0].shape[1], 2)
            for k, x in extra.items():
                assert x[t:t + bc_frame_stack].shape[0] == bc_frame_stack, k
            walked["bc"] += 1
    return walked


if __name__ == "__main__":
    print(json.dumps(atm_walk(Path(sys.argv[1]), extra_state_keys=("joint_states", "gripper_states"))))
