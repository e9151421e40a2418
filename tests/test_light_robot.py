"""The light robot must render faster-to-draw meshes without changing anything physical."""

import numpy as np
import pytest

from hinflow.envs.light_panda import build, triangle_count


def test_light_meshes_are_small_and_reproducible(tmp_path):
    urdf = build(tmp_path / "a")
    again = build(tmp_path / "b")
    n = triangle_count(urdf.parent)
    assert 10_000 < n < 30_000  # stock links: ~135k triangles
    assert "d415.stl" not in urdf.read_text()
    import trimesh

    for f in sorted((urdf.parent / "visual").glob("*.glb")):  # same geometry on every build (file bytes may differ)
        a, b = (trimesh.load(p, force="scene").dump(concatenate=True) for p in (f, again.parent / "visual" / f.name))
        np.testing.assert_array_equal(a.vertices, b.vertices)
        np.testing.assert_array_equal(a.faces, b.faces)


@pytest.mark.sim
def test_same_kinematics_as_stock_robot():
    from hinflow.envs import make_env

    actions = np.random.default_rng(0).uniform(-1, 1, (25, 4)).astype(np.float32)
    traj = {}
    for light in (False, True):
        env = make_env("maniskill/poke-cube", light_robot=light, image_size=64)
        obs, _ = env.reset(seed=7)
        q = [env.sim.agent.robot.get_qpos().numpy()[0]]
        for a in actions:
            obs, *_ = env.step(a)
            q.append(env.sim.agent.robot.get_qpos().numpy()[0])
        traj[light] = np.array(q)
        env.close()
    np.testing.assert_allclose(traj[True], traj[False], atol=1e-5)
