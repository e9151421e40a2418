"""Episode folders to and from ATM's layout (hinflow.data.atm), checked with a reader that follows ATM's
dataloader (atm/dataloader/base_dataset.py, track_dataloader.py): its keys, shapes and file discovery."""
import os
import re
import subprocess
import sys
from pathlib import Path

import h5py
import imageio.v3 as iio
import numpy as np
import pytest

from hinflow.data.atm import SEED_EVERY, TASK_EMB_SIZE, export_atm, import_atm
from hinflow.data.hdf5 import episode_files, read_episode

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts" / "interop"))
from atm_rules import atm_walk  # noqa: E402


def atm_like_read(folder: Path, extra_state_keys=()) -> list[dict]:
    """What ATM's datasets do with a folder: glob *.hdf5 (natural order), load every key, find the views as the
    root keys other than actions/task_emb_bert/extra_states, take T from video[0], index tracks[0] and vis[0],
    and read the frames from <folder>/../images/<demo>/<view>_<t>.png (cache_all=True, cache_image=False)."""
    def h5_to_dict(g):
        return {k: h5_to_dict(v) if isinstance(v, h5py.Group) else np.array(v) for k, v in g.items()}

    def natural(p):
        return [int(s) if s.isdigit() else s for s in re.split(r"(\d+)", os.path.basename(p))]

    out = []
    for fn in sorted((str(p) for p in Path(folder).glob("*.hdf5")), key=natural):
        with h5py.File(fn, "r") as f:
            demo = h5_to_dict(f)
        views = sorted(k for k in demo["root"] if k not in ("actions", "task_emb_bert", "extra_states"))
        T = demo["root"][views[0]]["video"][0].shape[0]
        item = {"views": views, "T": T, "actions": demo["root"]["actions"], "task_emb": demo["root"]["task_emb_bert"],
                "extra": {k: demo["root"]["extra_states"][k] for k in extra_state_keys}}
        images = os.path.join(os.path.dirname(os.path.dirname(fn)), "images", os.path.basename(fn).split(".")[0])
        for v in views:
            vid, tracks, vis = demo["root"][v]["video"][0], demo["root"][v]["tracks"][0], demo["root"][v]["vis"][0]
            assert vid.shape[:2] == (T, 3) and vid.dtype == np.uint8
            assert tracks.shape[0] == T and tracks.shape[2] == 2 and vis.shape == tracks.shape[:2]
            png = iio.imread(os.path.join(images, f"{v}_{T - 1}.png"))
            item[v] = {"video": vid, "tracks": tracks, "vis": vis, "last_png": png}
        out.append(item)
    return out


@pytest.mark.sim
def test_place_sphere_demos_round_trip_through_atm_and_atm_reads_the_export(tiny_pipeline, tmp_path):
    demos = tiny_pipeline["demos"]
    r = export_atm(demos, tmp_path / "atm", progress=False, val_fraction=0.5)
    assert r["episodes"] == 2 and r["train"] == 1 and r["val"] == 1
    train = atm_like_read(tmp_path / "atm" / "train", extra_state_keys=("ee_pos", "ee_ori", "joint_states", "gripper_states"))
    val = atm_like_read(tmp_path / "atm" / "val")
    assert len(train) == len(val) == 1
    ours = [read_episode(p) for p in episode_files(demos)]
    for got, ep in zip(train + val, ours):
        assert got["views"] == ["agentview", "eye_in_hand"] and got["T"] == ep.num_steps
        assert got["actions"].shape == ep.actions.shape and got["task_emb"].shape == (TASK_EMB_SIZE,)
        for atm_view, view in (("agentview", "third"), ("eye_in_hand", "wrist")):
            v = ep.views[view]
            np.testing.assert_array_equal(got[atm_view]["video"].transpose(0, 2, 3, 1), v.video)
            np.testing.assert_array_equal(got[atm_view]["last_png"], v.video[-1])
            # one fixed point set: the query points of steps 0, 8, 16, ... (and any step none of them is seen at),
            # each followed both ways: exact at its own step
            n, tracks = v.points.shape[1] // v.point_sets, got[atm_view]["tracks"]
            assert tracks.shape[1] % n == 0 and tracks.shape[1] >= n * -(-ep.num_steps // SEED_EVERY)
            for k, s in enumerate(range(0, ep.num_steps, SEED_EVERY)):
                np.testing.assert_allclose(tracks[s, k * n:(k + 1) * n], v.points[s, v.point_set(0)], atol=1e-6)
            assert got[atm_view]["vis"].any(1).all()  # at every step some point is visible
    np.testing.assert_array_equal(train[0]["extra"]["ee_pos"], ours[0].proprio[:, :3])  # TCP position, then quaternion
    np.testing.assert_array_equal(train[0]["extra"]["ee_ori"], ours[0].proprio[:, 3:7])
    assert ours[0].robot_qpos is not None  # the simulator's joints: what ATM's BC configs read
    np.testing.assert_array_equal(train[0]["extra"]["joint_states"], ours[0].robot_qpos[:, :7])
    np.testing.assert_array_equal(train[0]["extra"]["gripper_states"], ours[0].robot_qpos[:, 7:9])
    for split in ("train", "val"):
        walk = atm_walk(tmp_path / "atm" / split, extra_state_keys=("joint_states", "gripper_states"))
        assert walk["pretrain"] == 2 * walk["bc"] > 0 and walk["raised"] == [], walk["raised"][:3]

    back = import_atm(tmp_path / "atm", tmp_path / "back", progress=False)
    assert back["episodes"] == 2 and back["kind"] == "demos"
    for a, b in zip(ours, [read_episode(p) for p in episode_files(tmp_path / "back")]):
        assert (a.task, a.kind, a.seed, a.env_id, a.task_id, a.point_groups, a.body_names) == \
               (b.task, b.kind, b.seed, b.env_id, b.task_id, b.point_groups, b.body_names)
        for key in ("actions", "proprio", "success", "task_emb", "robot_qpos"):
            np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
        for view in ("third", "wrist"):
            for key in ("video", "points", "tracks", "vis", "seg", "past", "past_vis"):
                x, y = getattr(a.views[view], key), getattr(b.views[view], key)
                assert (x is None) == (y is None), key
                if x is not None:
                    np.testing.assert_array_equal(x, y)


def write_atm_file(path: Path, T=24, N=40, size=32, seed=0):
    """An episode file as ATM's preprocess_libero.py writes one (no hinflow attributes)."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(0.1, 0.9, (N, 2))
    drift = rng.normal(0, 0.01, (N, 2))
    with h5py.File(path, "w") as f:
        root = f.create_group("root")
        root.create_dataset("actions", data=rng.normal(size=(T, 7)).astype(np.float32))
        root.create_dataset("task_emb_bert", data=rng.normal(size=768).astype(np.float32))
        es = root.create_group("extra_states")
        es.create_dataset("joint_states", data=rng.normal(size=(T, 7)))
        es.create_dataset("gripper_states", data=rng.normal(size=(T, 2)))
        for view in ("agentview", "eye_in_hand"):
            g = root.create_group(view)
            g.create_dataset("video", data=rng.integers(0, 255, (1, T, 3, size, size), dtype=np.uint8))
            tracks = start[None] + np.arange(T)[:, None, None] * drift[None]
            g.create_dataset("tracks", data=tracks[None].astype(np.float32))
            g.create_dataset("vis", data=(rng.random((1, T, N)) > 0.1))


def test_atm_files_become_per_step_labels_and_go_back_unchanged(tmp_path):
    src = tmp_path / "task_demo"
    src.mkdir()
    for i in (0, 2, 10):  # natural order: demo_2 before demo_10
        write_atm_file(src / f"demo_{i}.hdf5", seed=i)
    r = import_atm(src, tmp_path / "ours", task="real/libero-like", progress=False)
    assert r == {"out": str(tmp_path / "ours"), "episodes": 3, "kind": "demos", "steps": 72}
    eps = [read_episode(p) for p in episode_files(tmp_path / "ours")]
    with h5py.File(src / "demo_2.hdf5") as f:
        fixed, vis = f["root/agentview/tracks"][0], f["root/agentview/vis"][0]
        proprio = np.concatenate([f["root/extra_states/gripper_states"][()], f["root/extra_states/joint_states"][()]], 1)
        actions = f["root/actions"][()]
    ep = eps[1]
    v = ep.views["third"]
    T = len(fixed)
    for t in (0, 5, T - 1):
        np.testing.assert_array_equal(v.points[t], fixed[t])
        for k in (0, 1, 16):
            np.testing.assert_array_equal(v.tracks[t, k], fixed[min(t + k, T - 1)])
            np.testing.assert_array_equal(v.vis[t, k], vis[min(t + k, T - 1)])
        np.testing.assert_array_equal(v.past[t], fixed[max(t - 1, 0)])
    np.testing.assert_array_equal(ep.actions, actions)
    np.testing.assert_allclose(ep.proprio, proprio, rtol=1e-6)  # extra_states in sorted key order
    assert ep.kind == "demos" and not ep.success_recorded

    export_atm(tmp_path / "ours", tmp_path / "again", progress=False)
    with h5py.File(src / "demo_2.hdf5") as f, h5py.File(tmp_path / "again" / "demo_1.hdf5") as g:
        for view in ("agentview", "eye_in_hand"):
            for key in ("video", "tracks", "vis"):
                np.testing.assert_array_equal(f[f"root/{view}/{key}"][()], g[f"root/{view}/{key}"][()])
        np.testing.assert_array_equal(f["root/actions"][()], g["root/actions"][()])

    few = import_atm(src, tmp_path / "few", task="real/libero-like", kind="videos", max_points=8, progress=False)
    ep = read_episode(episode_files(tmp_path / "few")[0])
    assert few["kind"] == "videos" and ep.actions is None and ep.views["wrist"].points.shape[1:] == (8, 2)


def test_a_planner_trains_on_an_imported_atm_folder(tmp_path):
    from hinflow.planner.track_transformer import PlannerConfig
    from hinflow.train.planner import TrainPlannerConfig, train_planner

    src = tmp_path / "task_demo"
    src.mkdir()
    write_atm_file(src / "demo_0.hdf5", N=32)
    import_atm(src, tmp_path / "videos", task="real/libero-like", kind="videos", progress=False)
    cfg = TrainPlannerConfig(data=(tmp_path / "videos",), out=tmp_path / "planner", steps=3, batch_size=4,
                             val_fraction=0.0, model=PlannerConfig(image_size=32, patch_size=16, dim=32, depth=1,
                                                                   heads=2), progress=False, threads=1)
    train_planner(cfg)
    assert (tmp_path / "planner" / "planner.pt").exists()


def test_cli_names_what_is_missing_in_one_line(tmp_path):
    src = tmp_path / "task_demo"
    src.mkdir()
    write_atm_file(src / "demo_0.hdf5")
    hinflow = [sys.executable, "-m", "hinflow.cli"]
    r = subprocess.run([*hinflow, "import", str(src), "--out", str(tmp_path / "o"), "--no-progress"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "pass --task" in r.stderr, r.stderr
    assert not (tmp_path / "o").exists()
    r = subprocess.run([*hinflow, "import", str(tmp_path), "--out", str(tmp_path / "o"), "--task", "x"],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "no *.hdf5 files" in r.stderr
    import_atm(src, tmp_path / "ours", task="x", progress=False)
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "keep.txt").write_text("mine")
    r = subprocess.run([*hinflow, "export", str(tmp_path / "ours"), "--out", str(tmp_path / "taken")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "already exists" in r.stderr and r.stderr.startswith("hinflow: error:"), r.stderr
    assert os.listdir(tmp_path / "taken") == ["keep.txt"]
