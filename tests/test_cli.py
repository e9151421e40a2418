import subprocess
import sys

import imageio.v2 as imageio
import pytest


@pytest.mark.sim
def test_show_flows_writes_video_and_strip(tmp_path):
    out = tmp_path / "flows.mp4"
    r = subprocess.run([sys.executable, "-m", "hinflow.cli", "show-flows", "--task", "maniskill/poke-cube",
                        "--out", str(out), "--max-steps", "20", "--image-size", "64"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    frames = imageio.mimread(out, memtest=False)
    assert len(frames) == 21 and frames[0].shape == (256, 512, 3)  # 2 views x 4x upscale of 64 px
    assert imageio.imread(out.with_suffix(".png")).shape == (256, 512 * 6, 3)


def test_unknown_task_is_one_clear_error(tmp_path):
    r = subprocess.run([sys.executable, "-m", "hinflow.cli", "show-flows", "--task", "nope", "--out", str(tmp_path / "x.mp4")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0
    assert "unknown task 'nope'; valid tasks: " in r.stderr
    assert "maniskill/place-sphere" in r.stderr and "libero/place-butter" in r.stderr
    assert "Traceback" not in r.stderr
