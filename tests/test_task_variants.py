"""The paper's ManiSkill variants and the stock tasks: what the live envs do matches the task registry, and data of
one variant is never taken for another's."""
import json
import subprocess
import sys

import numpy as np
import pytest

from hinflow.tasks import get_task

pytestmark = pytest.mark.sim

MANISKILL = [f"maniskill/{t}{v}" for t in ("place-sphere", "pull-cube-tool", "poke-cube") for v in ("", "-v1")]


@pytest.mark.parametrize("task", MANISKILL)
def test_live_env_matches_the_registry(task):
    from hinflow.envs.task_facts import measure_task

    spec = get_task(task)
    facts = measure_task(task, resets=12)
    for body, ((x0, x1), (y0, y1)) in spec.layout:
        got = facts["objects"][body]
        assert x0 - 1e-3 <= got["x"][0] <= got["x"][1] <= x1 + 1e-3, (body, got, (x0, x1))
        assert y0 - 1e-3 <= got["y"][0] <= got["y"][1] <= y1 + 1e-3, (body, got, (y0, y1))
        # not stuck at one point: 12 resets spread over a good part of each range
        assert got["x"][1] - got["x"][0] > 0.3 * (x1 - x0) and got["y"][1] - got["y"][0] > 0.3 * (y1 - y0)
    eye, target, _fov = spec.third_camera_pose
    np.testing.assert_allclose(facts["third_camera"]["eye"], eye, atol=1e-3)
    np.testing.assert_allclose(facts["third_camera"]["target"], target, atol=1e-3)
    assert facts["third_camera"]["target_off_axis_m"] < 1e-3
    # proprio: the TCP pose (7), plus the finger opening only where the task asks for it
    assert facts["proprio_dim"] == 7 + ("gripper_opening" in spec.proprio)
    assert ("gripper_opening" in spec.proprio) == task.endswith("-v1")


def test_stock_camera_is_untouched():
    """The -v1 tasks state their env's own third camera; applying it must reproduce the stock extrinsics."""
    import gymnasium as gym
    import mani_skill.envs  # noqa: F401

    from hinflow.envs import make_env

    env = make_env("maniskill/place-sphere-v1", image_size=64)
    try:
        ours = env.reset(seed=0)[0]["cams"]["third"]
    finally:
        env.close()
    stock = gym.make("PlaceSphere-v1", obs_mode="rgb", sim_backend="physx_cpu", render_backend="cpu", num_envs=1,
                     sensor_configs=dict(width=64, height=64))
    try:
        raw = stock.reset(seed=0)[0]["sensor_param"]["base_camera"]
        np.testing.assert_allclose(ours["E"], raw["extrinsic_cv"][0].numpy(), atol=1e-6)
        np.testing.assert_allclose(ours["K"], raw["intrinsic_cv"][0].numpy(), atol=1e-4)
    finally:
        stock.close()


def test_paper_wrist_camera_sits_behind_its_hidden_housing():
    """The variants move the wrist camera back from its mount (their fork's robots); the housing it would look
    through is hidden, so it is in no camera's segmentation."""
    from hinflow.envs import make_env

    for task in ("maniskill/place-sphere", "maniskill/place-sphere-v1"):
        env = make_env(task, image_size=64)
        try:
            obs, _ = env.reset(seed=0)
            housing = env.body_names.index("camera_link")
            seen = any((obs["seg"][v] == housing).any() for v in ("third", "wrist"))
            link = env.sim.agent.robot.links_map["camera_link"].pose.raw_pose[0].numpy()
            cam = -obs["cams"]["wrist"]["E"][:3, :3].T @ obs["cams"]["wrist"]["E"][:3, 3]
        finally:
            env.close()
        offset = np.linalg.norm(cam - link[:3])
        if task.endswith("-v1"):
            assert offset < 1e-4  # the stock mount: at the link itself
        else:
            assert not seen
            assert abs(offset - np.linalg.norm(get_task(task).wrist_camera_offset)) < 1e-4


def _write_v1_dataset(folder, legacy: bool):
    """A collection as it was written before the paper variants took the plain names (task says place-sphere,
    no env id), or as written now for the -v1 task."""
    import h5py

    from hinflow.data.hdf5 import EpisodeData, ViewData, write_episode

    T, N = 3, 4
    view = ViewData(video=np.zeros((T, 16, 16, 3), np.uint8), points=np.zeros((T, N, 2), np.float32),
                    tracks=np.zeros((T, 17, N, 2), np.float32), vis=np.ones((T, 17, N), bool))
    ep = EpisodeData(task="maniskill/place-sphere-v1", kind="demos", seed=0, proprio=np.zeros((T, 8), np.float32),
                     success=np.zeros(T, bool), views={"third": view, "wrist": view},
                     actions=np.zeros((T, 4), np.float32))
    folder.mkdir(parents=True)
    path = write_episode(folder / "episode_00000.h5", ep)
    manifest = {"task": "maniskill/place-sphere-v1", "env_id": "PlaceSphere-v1", "kind": "demos", "base_seed": 0,
                "attempts": 1, "successes": 1, "written": 1, "point_sets": 1}
    if legacy:
        with h5py.File(path, "r+") as f:
            del f["root"].attrs["env_id"]
            f["root"].attrs["task"] = "maniskill/place-sphere"
        manifest["task"] = "maniskill/place-sphere"
        del manifest["env_id"]
    (folder / "collection.json").write_text(json.dumps(manifest))
    return path


@pytest.mark.parametrize("legacy", [False, True])
def test_data_of_another_variant_is_refused_in_one_line(tmp_path, legacy):
    from hinflow.data.hdf5 import read_episode

    demos = tmp_path / "demos"
    path = _write_v1_dataset(demos, legacy)
    before = path.read_bytes()
    ep = read_episode(path)
    assert (ep.task, ep.env_id) == ("maniskill/place-sphere-v1", "PlaceSphere-v1")  # what it was made on
    r = subprocess.run([sys.executable, "-m", "hinflow.cli", "collect", "--task", "maniskill/place-sphere", "--kind",
                        "demos", "--episodes", "2", "--out", str(demos), "--resume"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr[-2000:]
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    assert "PlaceSphere-v1" in lines[0] and "not of maniskill/place-sphere (PlaceSphere-v2)" in lines[0]
    assert path.read_bytes() == before and len(list(demos.glob("*.h5"))) == 1


STOCK_MAKE = r"""
import json, sys
import gymnasium as gym
import numpy as np
import hinflow.envs.maniskill_variants  # the one import another program needs
from hinflow.envs import make_env
from hinflow.experts import expert_episode
from hinflow.tasks import get_task

spec = get_task(sys.argv[1])
env = gym.make(spec.env_id, obs_mode="state", sim_backend="physx_cpu", render_backend="cpu", num_envs=1,
               control_mode=spec.control_mode, robot_uids="panda_wristcam", reconfiguration_freq=1)
u = env.unwrapped
ours = make_env(spec.name)
names = [b for b, _ in spec.layout]
xy = {b: [] for b in names}
for seed in range(8):
    env.reset(seed=seed)
    obs, _ = ours.reset(seed=seed)
    for b in names:
        p = getattr(u, {"sphere": "obj"}.get(b, b)).pose.p[0, :2].numpy()
        np.testing.assert_allclose(p, obs["body_poses"][ours.body_names.index(b)][:2, 3], atol=1e-4)
        xy[b].append(p.tolist())
# The success rule: the scripted expert's episode in our env, replayed from the same state in the stock-made one
# (hinflow's wrapper turns the gripper at reset, so the arm's joints are copied over)
ours.reset(seed=0)
q0 = ours.u.agent.robot.get_qpos().clone()
ep = expert_episode(ours, 0)
env.reset(seed=0)
u.agent.reset(q0)
u.agent.controller.reset()
stock = [bool(env.step(a)[4]["success"][0]) for a in ep.actions]
from mani_skill.utils.registration import REGISTERED_ENVS
print(json.dumps({"xy": xy, "ours_success": ep.success, "stock_success": stock,
                  "max_steps": REGISTERED_ENVS[spec.env_id].max_episode_steps}))
"""
@pytest.mark.parametrize("task", ["maniskill/place-sphere", "maniskill/pull-cube-tool", "maniskill/poke-cube"])
def test_stock_gym_make_builds_the_paper_variant(task):
    """After one import, another program's plain gym.make(env id) builds the registry's layout, with no kwargs;
    its objects start where ours do and its success is ours under the same actions."""
    spec = get_task(task)
    r = subprocess.run([sys.executable, "-c", STOCK_MAKE, task], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["max_steps"] == spec.horizon
    assert out["ours_success"][-1] and out["stock_success"][-1]  # the expert's episode succeeds in both
    assert not out["stock_success"][0]
    for body, ((x0, x1), (y0, y1)) in spec.layout:
        pts = np.asarray(out["xy"][body])
        if not (task.endswith("poke-cube") and body == "cube"):  # PokeCube's cube x follows the peg's
            assert (x0 - 1e-3 <= pts[:, 0]).all() and (pts[:, 0] <= x1 + 1e-3).all(), (body, pts)
        assert (y0 - 1e-3 <= pts[:, 1]).all() and (pts[:, 1] <= y1 + 1e-3).all(), (body, pts)
