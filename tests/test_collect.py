"""Collection survives being killed: finished episodes stay valid and --resume completes the set."""
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from hinflow.data.hdf5 import TMP_SUFFIX, episode_files, read_episode

pytestmark = pytest.mark.sim


def _collect(out, *extra):
    return [sys.executable, "-m", "hinflow.cli", "collect", "--task", "maniskill/place-sphere", "--kind", "demos",
            "--episodes", "4", "--image-size", "64", "--out", str(out), *extra]


def test_killed_collection_resumes_to_requested_count(tmp_path):
    out = tmp_path / "demos"
    proc = subprocess.Popen(_collect(out), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while time.time() < deadline and len(episode_files(out) if out.exists() else []) < 2:
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = episode_files(out)
    assert 2 <= len(before) < 4, "the kill should land mid-collection"
    for p in before:
        read_episode(p)  # every file left behind is complete
    (out / ("episode_00009" + TMP_SUFFIX)).write_bytes(b"half an episode")  # as if killed while writing

    # Without --resume an existing dataset is never touched.
    r = subprocess.run(_collect(out), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "pass --resume" in r.stderr

    # Nor is it extended with episodes labelled differently (the policy dataset weighs steps by point sets).
    r = subprocess.run(_collect(out, "--resume", "--point-sets", "4"), capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "1 query-point sets per step, not 4" in r.stderr
    assert len(episode_files(out)) == len(before)

    r = subprocess.run(_collect(out, "--resume"), capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    files = episode_files(out)
    assert [p.name for p in files] == [f"episode_{i:05d}.h5" for i in range(4)]
    assert not list(out.glob("*" + TMP_SUFFIX))
    eps = [read_episode(p) for p in files]
    assert len({e.seed for e in eps}) == 4  # resumed with fresh seeds, no duplicate episode
    assert all(e.actions is not None and e.success.any() for e in eps)
    m = json.loads((out / "collection.json").read_text())
    assert m["written"] == 4 and m["attempts"] >= 4


def test_parallel_collection_writes_the_same_episodes(tmp_path):
    """Two expert processes write the same seeds, in the same order, with the same manifest as one, and the same
    episodes up to simulator noise: each attempt draws only from its own seed, but PhysX's state after earlier
    episodes in the same env shifts poses by ~1e-5 m, which can flip a few edge pixels."""
    from hinflow.data.collect import collect

    for w in (1, 2):
        collect("maniskill/place-sphere", 3, "videos", tmp_path / f"w{w}", image_size=64, progress=False, workers=w)
    one, two = ([read_episode(p) for p in episode_files(tmp_path / f"w{w}")] for w in (1, 2))
    assert [e.seed for e in one] == [e.seed for e in two] and len(one) == 3
    for a, b in zip(one, two):
        np.testing.assert_allclose(a.proprio, b.proprio, atol=1e-4)
        for view in a.views:
            assert (a.views[view].video != b.views[view].video).mean() < 0.02
            np.testing.assert_allclose(a.views[view].tracks, b.views[view].tracks, atol=0.01)  # 0.6 px at 64 px
    m1, m2 = (json.loads((tmp_path / f"w{w}" / "collection.json").read_text()) for w in (1, 2))
    assert m1 == m2


def test_kicked_videos_leave_the_experts_path_and_still_succeed(tmp_path):
    """--kick-prob: the same seeds' videos leave the clean expert's path (the TCP centimetres away) and are still
    successful episodes; the manifest records the kicks, a set is not resumed with others, and demos refuse them."""
    from hinflow.data.collect import collect
    from hinflow.errors import HinflowError

    clean = collect("maniskill/place-sphere", 2, "videos", tmp_path / "clean", image_size=64, progress=False)
    kicked = collect("maniskill/place-sphere", 2, "videos", tmp_path / "kicked", image_size=64, progress=False,
                     kick_prob=0.5, kick_noise=0.3)
    assert (clean["kick_prob"], clean["kick_noise"]) == (0.0, 0.0) and (kicked["kick_prob"], kicked["kick_noise"]) == (0.5, 0.3)
    a, b = ([read_episode(p) for p in episode_files(tmp_path / d)] for d in ("clean", "kicked"))
    assert [e.seed for e in a] == [e.seed for e in b]
    for x, y in zip(a, b):
        assert y.success.any()
        n = min(len(x.proprio), len(y.proprio), 12)  # the approach, before any grasp
        assert np.abs(x.proprio[:n, :3] - y.proprio[:n, :3]).max() > 0.01
    with pytest.raises(HinflowError, match="collected with --kick-prob 0.5, not 0.2"):
        collect("maniskill/place-sphere", 3, "videos", tmp_path / "kicked", image_size=64, progress=False,
                resume=True, kick_prob=0.2)
    with pytest.raises(HinflowError, match="--kick-prob is for videos"):
        collect("maniskill/place-sphere", 1, "demos", tmp_path / "demos", image_size=64, progress=False, kick_prob=0.5)
    assert len(episode_files(tmp_path / "kicked")) == 2 and not (tmp_path / "demos").exists()
