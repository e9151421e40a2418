"""NaN or infinite numbers stop where they enter: on reading data, at the first bad loss, before any checkpoint."""
import subprocess
import sys

import h5py
import numpy as np
import pytest
import torch

from hinflow.data.hdf5 import DatasetError, read_episode, write_episode
from hinflow.guards import NonFiniteError
from test_data_format import _episode


def _demos(folder, n=2, **arrays):
    folder.mkdir(parents=True)
    for i in range(n):
        ep = _episode(T=12, N=5, H=32, seed=i)
        for key, value in arrays.items():
            setattr(ep, key, value(ep))
        write_episode(folder / f"episode_{i:05d}.h5", ep)
    return folder


def test_reading_a_file_with_nan_actions_names_file_key_and_step(tmp_path):
    f = _demos(tmp_path / "demos", n=1) / "episode_00000.h5"
    with h5py.File(f, "r+") as h:
        h["root/actions"][4, 1] = np.nan
    with pytest.raises(DatasetError, match=r"episode_00000\.h5: non-finite values in 'actions' \(1 of 48, the first at step 4\)"):
        read_episode(f)


def test_writing_nan_tracks_is_refused_and_leaves_no_file(tmp_path):
    ep = _episode()
    ep.views["wrist"].tracks[2, 3, 0, 1] = np.inf
    with pytest.raises(DatasetError, match="'wrist/tracks'"):
        write_episode(tmp_path / "e.h5", ep)
    assert not list(tmp_path.iterdir())


def test_a_checkpoint_with_nan_weights_is_never_written(tmp_path):
    from hinflow.runlog import save_checkpoint

    path = tmp_path / "policy.pt"
    save_checkpoint(path, {"kind": "policy", "state_dict": {"w": torch.ones(3)}})
    before = path.read_bytes()
    with pytest.raises(NonFiniteError, match=r"'state_dict\.w' holds non-finite values"):
        save_checkpoint(path, {"kind": "policy", "state_dict": {"w": torch.tensor([1.0, float("nan"), 0.0])}})
    assert path.read_bytes() == before and not (tmp_path / "policy.pt.tmp").exists()


def test_a_checkpoint_with_nan_weights_is_refused_on_loading(tmp_path):
    from hinflow.errors import HinflowError
    from hinflow.runlog import load_checkpoint

    path = tmp_path / "old.pt"
    torch.save({"kind": "policy", "state_dict": {"layer.w": torch.tensor([float("inf")])}}, path)
    with pytest.raises(HinflowError, match=r"old\.pt: 'state_dict\.layer\.w' holds non-finite values"):
        load_checkpoint(path, "policy")


def _tiny_policy():
    from hinflow.policy.configuration import PolicyConfig

    return PolicyConfig(image_size=32, dim=32, spatial_depth=1, temporal_depth=1, heads=2, head_hidden=64, conv_channels=8)


def test_pretraining_stops_at_the_first_infinite_loss_and_writes_nothing(tmp_path):
    from hinflow.train.pretrain import PretrainConfig, pretrain

    demos = _demos(tmp_path / "demos", actions=lambda ep: np.full_like(ep.actions, 1e30))  # finite, but squared: inf
    out = tmp_path / "pretrain"
    with pytest.raises(NonFiniteError, match="pretrain: the loss is (inf|nan) at update 1"):
        pretrain(PretrainConfig(demos=demos, out=out, method="bc", steps=3, batch_size=4, policy=_tiny_policy(),
                                progress=False, threads=1, precision="fp32"))
    assert not (out / "policy.pt").exists()


def test_planner_training_stops_at_the_first_infinite_loss(tmp_path):
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.train.planner import TrainPlannerConfig, train_planner

    def huge(ep):
        for v in ep.views.values():
            v.tracks[:] = 1e30
        return ep.views

    videos = _demos(tmp_path / "videos", views=huge)
    out = tmp_path / "planner"
    with pytest.raises(NonFiniteError, match="train-planner: the loss is (inf|nan) at update 1"):
        train_planner(TrainPlannerConfig(data=(videos,), out=out, steps=3, batch_size=4, val_fraction=0.0,
                                         model=PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1, heads=2),
                                         progress=False, threads=1, precision="fp32"))
    assert not (out / "planner.pt").exists()


def test_cli_names_a_nan_demo_in_one_line(tmp_path):
    demos = _demos(tmp_path / "demos", n=1)
    with h5py.File(demos / "episode_00000.h5", "r+") as h:
        h["root/proprio"][0, 0] = np.nan
    r = subprocess.run([sys.executable, "-m", "hinflow.cli", "pretrain", "--demos", str(demos), "--method", "bc",
                        "--out", str(tmp_path / "p"), "--steps", "2"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "episode_00000.h5: non-finite values in 'proprio'" in r.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "p" / "policy.pt").exists()
