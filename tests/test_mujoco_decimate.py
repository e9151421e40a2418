"""In-memory decimation of visual-only MuJoCo meshes (what makes LIBERO render fast on CPU)."""
import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco", reason="mujoco comes with the LIBERO extra (make libero)")
trimesh = pytest.importorskip("trimesh")

from hinflow.envs.mujoco_decimate import decimate_visual_meshes, visual_only_meshes  # noqa: E402


def _model(split: bool = False):
    """A 5120-face sphere, drawn and collided with. split: every face has its own three vertices, like a
    textured mesh cut at its UV seams everywhere (the simplifier must see through that)."""
    sphere = trimesh.creation.icosphere(4)
    verts, faces = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    if split:
        verts, faces = verts[faces.ravel()], np.arange(faces.size).reshape(-1, 3)
    v = " ".join(f"{x:.6f}" for x in verts.ravel())
    f = " ".join(str(i) for i in faces.ravel())
    xml = f"""<mujoco><asset>
      <mesh name="vis" vertex="{v}" face="{f}"/><mesh name="col" vertex="{v}" face="{f}"/></asset>
      <worldbody><body name="ball" pos="0 0 1"><freejoint/>
        <geom type="mesh" mesh="vis" contype="0" conaffinity="0" group="1"/>
        <geom type="mesh" mesh="col" group="3"/></body></worldbody></mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


@pytest.mark.parametrize("split", [False, True])
def test_only_visual_meshes_shrink_and_faces_stay_valid(split):
    m = _model(split)
    vis, col = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MESH, n) for n in ("vis", "col"))
    assert visual_only_meshes(m) == [vis]
    col_faces = m.mesh_face[m.mesh_faceadr[col]:m.mesh_faceadr[col] + m.mesh_facenum[col]].copy()
    n0 = int(m.mesh_facenum[vis])
    stats = decimate_visual_meshes(m, keep=0.25, min_faces=100)
    assert stats["meshes"] == 1
    n1 = int(m.mesh_facenum[vis])
    assert 0.15 * n0 < n1 < 0.35 * n0
    faces = m.mesh_face[m.mesh_faceadr[vis]:m.mesh_faceadr[vis] + n1]
    assert faces.min() >= 0 and faces.max() < m.mesh_vertnum[vis]
    assert (faces[:, 0] != faces[:, 1]).all() and (faces[:, 1] != faces[:, 2]).all()
    np.testing.assert_array_equal(m.mesh_face[m.mesh_faceadr[col]:m.mesh_faceadr[col] + m.mesh_facenum[col]], col_faces)
    # The kept faces still close the sphere: their area is (nearly) the sphere's. Loose patches eaten by the
    # simplifier, or faces simply dropped, leave holes and a fraction of the area.
    verts = m.mesh_vert[m.mesh_vertadr[vis]:m.mesh_vertadr[vis] + m.mesh_vertnum[vis]]
    assert np.abs(np.linalg.norm(verts[np.unique(faces)], axis=1) - 1).max() < 1e-5

    def area(f):
        a, b, c = verts[f[:, 0]], verts[f[:, 1]], verts[f[:, 2]]
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()

    assert area(faces) > 0.9 * area(col_faces)


def test_small_meshes_are_left_alone():
    m = _model()
    stats = decimate_visual_meshes(m, keep=0.25, min_faces=10_000)
    assert stats["meshes"] == 0 and stats["faces_after"] == stats["faces_before"]
