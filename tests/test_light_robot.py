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
def test_expert_episode_with_contacts_stays_within_a_tenth_of_a_millimetre_of_the_stock_robot():
    """The bound docs/performance.md states for PlaceSphere and PokeCube (scripts/sim_reproducibility.py measures
    it over 10 seeds per task; PokeCube seed 2 is the largest there, 0.04 mm): the whole scripted episode, the
    poke's contacts included, not only free-space steps."""
    from hinflow.envs import make_env
    from hinflow.experts import expert_episode

    tcp, success = {}, {}
    for light in (False, True):
        env = make_env("maniskill/poke-cube", light_robot=light, image_size=64)
        ep = expert_episode(env, 2)
        tcp[light], success[light] = np.stack([o["tcp_pos"] for o in ep.observations]), ep.succeeded
        env.close()
    assert len(tcp[True]) == len(tcp[False]) > 50 and success[True] == success[False] is True
    gap = np.linalg.norm(tcp[True] - tcp[False], axis=1)
    assert gap.max() < 1e-4  # metres
