"""The LIBERO backend goes through the same code paths as ManiSkill: observation format, ground-truth tracking,
experts and collection. Needs `make libero` (which `make test` runs)."""
import numpy as np
import pytest

from hinflow.tracking import Clip, GroundTruthTracker
from hinflow.tracking.label import default_samplers, label_episode
from test_sim_tracking import _landed_elsewhere, assert_points_stay_on_their_bodies

pytestmark = [pytest.mark.sim, pytest.mark.libero]


def test_observation_format(libero_butter_env):
    env = libero_butter_env
    obs, info = env.reset(seed=0)
    assert info["success"] is False
    for view in ("third", "wrist"):
        assert obs["rgb"][view].shape == (128, 128, 3) and obs["rgb"][view].dtype == np.uint8
        assert obs["depth"][view].shape == (128, 128) and (obs["depth"][view] > 0).mean() > 0.95
        seg = obs["seg"][view]
        assert seg.min() >= 0 and seg.max() < len(env.body_names)
        assert obs["cams"][view]["E"].shape == (3, 4)
    assert obs["proprio"].shape == (9,)  # 7 joints + 2 fingers
    assert obs["body_poses"].shape == (len(env.body_names), 4, 4)
    # The butter's body origin projects onto butter pixels: intrinsics, extrinsics and the image flip agree.
    butter = env.seg_ids(["butter_1_main"])[0]
    p = obs["body_poses"][butter][:3, 3]
    cam = obs["cams"]["third"]
    x = cam["K"] @ (cam["E"][:, :3] @ p + cam["E"][:, 3])
    u, v = x[:2] / x[2]
    rows, cols = np.nonzero(obs["seg"]["third"] == butter)
    assert len(rows) > 10
    assert np.hypot(cols.mean() + 0.5 - u, rows.mean() + 0.5 - v) < 4.0
    assert env.action_space.shape == (4,)  # translation + gripper: no rotation for Place Butter


def test_seeds_below_50_are_the_shipped_init_states_others_are_fresh_placements(libero_butter_env):
    env = libero_butter_env
    butter = env.seg_ids(["butter_1_main"])[0]

    def start(seed):
        return env.reset(seed=seed)[0]["body_poses"][butter][:3, 3]

    np.testing.assert_allclose(start(3), start(3), atol=1e-6)
    np.testing.assert_allclose(start(1234), start(1234), atol=1e-6)
    assert np.linalg.norm(start(1234) - start(1235)) > 1e-3
    assert np.linalg.norm(start(3) - start(4)) > 1e-4


def test_expert_places_the_butter(libero_butter_episode):
    assert libero_butter_episode.succeeded


def test_points_stay_on_their_bodies(libero_butter_env, libero_butter_episode):
    assert_points_stay_on_their_bodies(libero_butter_env, libero_butter_episode)


def test_points_covered_by_other_bodies_are_flagged_occluded(libero_butter_env, libero_butter_episode):
    env, ep = libero_butter_env, libero_butter_episode
    samplers = default_samplers(env.spec_, env.body_names, env.image_size)
    clip = Clip.from_observations(ep.observations, "third")
    flows = label_episode(ep.observations, samplers, GroundTruthTracker(), np.random.default_rng(1))["third"]
    elsewhere = _landed_elsewhere(clip, flows)
    assert elsewhere.sum() > 50, "the episode should contain occlusions (fingers over the butter, the basket)"
    assert not flows.visible[elsewhere].any()
    assert flows.visible.mean() > 0.5


def test_place_book_may_turn_about_z_only():
    from hinflow.tasks import get_task

    spec = get_task("libero/place-book")
    assert spec.rotation_dofs == ("yaw",)
    assert all(get_task(f"libero/{t}").rotation_dofs == () for t in ("place-butter", "hide-chocolate", "close-microwave"))


def test_collect_a_libero_video_episode(tmp_path):
    """The ManiSkill collection path, unchanged, on a LIBERO task: one labelled episode on disk."""
    from hinflow.data.collect import collect
    from hinflow.data.hdf5 import episode_files, read_episode

    collect("libero/place-butter", 1, "videos", tmp_path / "v", progress=False)
    (f,) = episode_files(tmp_path / "v")
    ep = read_episode(f)
    assert ep.task == "libero/place-butter"
    assert ep.views["third"].points.shape[1] == 32  # 16 gripper + 16 butter
    assert ep.views["wrist"].points.shape[1] == 32
    assert ep.success.any()


def test_decimated_scene_renders_like_the_original(libero_butter_env):
    """The default env renders lighter meshes; the picture must stay the same scene (a broken decimation, with
    holes or scrambled texture coordinates, differs by tens of grey levels). The second scene, made and closed
    beside the first, must leave the first rendering as before: robosuite draws into whichever GL context is
    current, and the first scene drew black images and depth from nowhere once the second was closed."""
    from hinflow.envs import make_env

    env = libero_butter_env
    assert env.mesh_stats["faces_after"] < 0.6 * env.mesh_stats["faces_before"]
    original = make_env("libero/place-butter", mesh_keep=None)
    try:
        first = env.reset(seed=0)[0]
        b = original.reset(seed=0)[0]["rgb"]["third"].astype(int)
    finally:
        original.close()
    a = first["rgb"]["third"].astype(int)
    assert a.std() > 10  # a scene, not a blank image
    assert np.abs(a - b).mean() < 8.0
    again = env.reset(seed=0)[0]
    for key in ("rgb", "depth", "seg"):
        for view in ("third", "wrist"):
            np.testing.assert_allclose(again[key][view], first[key][view], atol=1e-5, err_msg=f"{key} {view}")


def test_same_seed_same_rollout(libero_butter_env):
    """Evaluation seeds mean something only if a seed fixes the whole episode (robosuite draws initial joint
    noise from numpy's global RNG; the env seeds it)."""
    env = libero_butter_env
    a = np.array([0.4, -0.2, -0.3, 1.0], np.float32)

    def rollout(seed):
        env.reset(seed=seed)
        return np.stack([env.step(a)[0]["proprio"] for _ in range(8)])

    first = rollout(2)
    env.reset(seed=7)  # something else in between, ending with the gripper closing
    for _ in range(10):
        env.step(np.array([0.0, 0.0, 0.0, -1.0], np.float32))
    # robosuite's gripper ramps its command; left as the last episode ended, the next reset opened it 3.8 mm less
    np.testing.assert_array_equal(rollout(2), first)


def test_a_closed_scene_collected_later_leaves_the_others_rendering_as_before(libero_butter_env):
    """robosuite frees a render context's GL objects in whichever GL context is current when it is collected; a scene
    closed, then collected after another had rendered, once deleted that one's textures and framebuffer."""
    import gc

    from hinflow.envs import make_env

    env = libero_butter_env
    other = make_env("libero/place-butter")
    other.reset(seed=0)
    other.close()
    first = env.reset(seed=0)[0]
    del other
    gc.collect()
    again = env.reset(seed=0)[0]
    for key in ("rgb", "depth", "seg"):
        for view in ("third", "wrist"):
            np.testing.assert_array_equal(again[key][view], first[key][view], err_msg=f"{key} {view}")


def test_culled_layered_passes_equal_robosuite_full_passes(libero_butter_env):
    """The default env's passes (envs/mujoco_render.py) against robosuite's own full render of the same scene, pixel
    for pixel, over random motion from a shipped init state and a random placement."""
    from hinflow.envs import make_env

    env = libero_butter_env
    assert env._passes["third"].cache_static and not env._passes["wrist"].cache_static  # the wrist camera moves
    full = make_env("libero/place-butter", exact_culling=False)
    rng = np.random.default_rng(0)
    try:
        for seed in (0, 1234):
            obs = [env.reset(seed=seed)[0]], [full.reset(seed=seed)[0]]
            for _ in range(8):
                a = rng.uniform(-1, 1, env.action_space.shape)
                obs[0].append(env.step(a)[0])
                obs[1].append(full.step(a)[0])
            for t, (o, f) in enumerate(zip(*obs)):
                for key in ("rgb", "depth", "seg"):
                    for view in ("third", "wrist"):
                        np.testing.assert_array_equal(o[key][view], f[key][view], err_msg=f"{key} {view} seed {seed} t {t}")
    finally:
        full.close()


def test_render_only_renders_what_is_asked_and_the_episode_stays_the_same(libero_butter_env):
    """Stages that read fewer images render fewer passes; the simulator, and so an expert's episode, is untouched."""
    from hinflow.envs.base import EnvConfigError

    env = libero_butter_env
    a = np.array([0.3, -0.2, -0.4, 1.0], np.float32)

    def rollout():
        return [env.reset(seed=5)[0]] + [env.step(a)[0] for _ in range(4)]

    full = rollout()
    try:
        env.render_only({"third": ("seg",)})
        part = rollout()
        env.render_only({})
        bare = rollout()
        with pytest.raises(EnvConfigError, match="third:depth"):
            env.render_only({"third": ("depth",)})
    finally:
        env.render_only(None)
    for f, p, b in zip(full, part, bare):
        for o in (p, b):
            np.testing.assert_array_equal(o["proprio"], f["proprio"])
            np.testing.assert_array_equal(o["body_poses"], f["body_poses"])
        np.testing.assert_array_equal(p["seg"]["third"], f["seg"]["third"])
        assert set(p["seg"]) == {"third"} and not p["rgb"] and not p["depth"]
        assert not b["rgb"] and not b["seg"] and not b["depth"]
    np.testing.assert_array_equal(rollout()[-1]["rgb"]["wrist"], full[-1]["rgb"]["wrist"])


def test_evaluation_renders_what_the_agent_reads_and_acts_the_same(libero_butter_env):
    """An evaluating agent reads RGB of both views and the third view's segmentation (its task-centric query points);
    rendering just those, it sees the same pixels and takes the same actions. Oracle planners read everything."""
    import torch

    from hinflow.agent import HinFlowAgent
    from hinflow.eval.rollouts import render_for
    from hinflow.policy.configuration import PolicyConfig
    from hinflow.policy.modeling import FlowPolicy
    from hinflow.tracking.samplers import GridSampler, TaskCentricSampler

    env = libero_butter_env
    torch.manual_seed(0)
    cfg = PolicyConfig(image_size=32, use_flows=False, dim=32, spatial_depth=1, temporal_depth=1, heads=2,
                       head_hidden=32, conv_channels=8, proprio_dim=9, action_dim=4)
    samplers = {"third": TaskCentricSampler.from_task(env.spec_, env.body_names), "wrist": GridSampler(128)}
    agent = HinFlowAgent(FlowPolicy(cfg).eval(), None, samplers, 0, np.random.default_rng(0), env_image_size=128)
    assert agent.render_passes() == {"third": ("rgb", "seg"), "wrist": ("rgb",)}

    def episode():
        agent.reset()
        agent.rng = np.random.default_rng(4)
        obs, out = env.reset(seed=4)[0], []
        for _ in range(3):
            a = agent(obs)
            out.append((a, obs))
            obs = env.step(a)[0]
        return out

    full = episode()
    try:
        render_for(env, agent)
        part = episode()
    finally:
        env.render_only(None)
    for (a, o), (b, p) in zip(full, part):
        np.testing.assert_array_equal(a, b)
        assert set(p["seg"]) == {"third"}  # depth comes with each RGB pass, read back at no extra cost
        np.testing.assert_array_equal(p["rgb"]["wrist"], o["rgb"]["wrist"])

    class Oracle:
        is_oracle = True

    agent.planner = Oracle()
    assert agent.render_passes() is None


@pytest.mark.parametrize("task", ["place-book", "hide-chocolate", "close-microwave"])
def test_every_paper_task_renders_both_views_and_its_expert_succeeds(task, libero_env):
    """Place Butter has the tests above; the other three paper tasks: an observation of the shared format, the
    fixed camera composited over its layer, and the scripted expert from a random placement (nothing rendered:
    experts read the simulator)."""
    from hinflow.experts import expert_episode

    env = libero_env(f"libero/{task}")
    try:
        obs, _ = env.reset(seed=1_000_000)
        for view in ("third", "wrist"):
            assert obs["rgb"][view].shape == (128, 128, 3) and obs["rgb"][view].std() > 10
            assert (obs["depth"][view] > 0).mean() > 0.95
            assert 0 <= obs["seg"][view].min() and obs["seg"][view].max() < len(env.body_names)
        hold = np.r_[np.zeros(env.action_space.shape[0] - 1), 1.0]
        for _ in range(4):  # a transparent geom (the microwave's door) joins the layer once it has stood still
            env.step(hold)
        assert env._passes["third"].stats["layered"] >= 2  # the static kitchen / study drawn once, not every step
        for group in env.spec_.bodies:  # the task's objects, where its query points are drawn, are in view
            assert np.isin(obs["seg"]["third"], env.seg_ids(list(group.seg_names))).sum() > 5, group.name
        env.render_only({})
        assert expert_episode(env, 1_000_000).succeeded
    finally:
        env.render_only(None)
