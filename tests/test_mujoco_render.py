"""Culled and layered camera passes (envs/mujoco_render.py) give the pixels of MuJoCo's full passes, on a small scene
made to break them: static and moving geoms overlapping, a geom outside the view, a site, a transparent geom, a
static geom recoloured. Needs mujoco (`make libero`)."""
from types import SimpleNamespace

import numpy as np
import pytest

pytestmark = [pytest.mark.sim, pytest.mark.libero]

SCENE = """
<mujoco>
  <visual><global offwidth="64" offheight="64"/><quality offsamples="0"/></visual>
  <asset><material name="glass" rgba="0.2 0.6 0.9 0.4"/></asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" castshadow="false"/>
    <camera name="fixed" pos="0 -1.6 1.2" xyaxes="1 0 0 0 0.6 0.8"/>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.5 0.5 0.5 1"/>
    <geom name="wall" type="box" pos="0 0.5 0.3" size="0.6 0.05 0.3" rgba="0.8 0.3 0.3 1"/>
    <geom name="behind_camera" type="sphere" pos="0 -3 1" size="0.2"/>
    <body name="post" pos="0.3 0.2 0.15"><geom type="cylinder" size="0.05 0.15" rgba="0.2 0.8 0.2 1"/></body>
    <body name="cube" pos="0 0 0.3">
      <freejoint/>
      <geom type="box" size="0.08 0.08 0.08" rgba="0.9 0.9 0.2 1"/>
      <site name="marker" pos="0 0 0.1" size="0.03" rgba="1 0 1 1"/>
    </body>
    <body name="pane" pos="-0.2 -0.2 0.25">
      <joint type="slide" axis="1 0 0"/>
      <geom name="pane_glass" type="box" size="0.15 0.01 0.15" material="glass"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def scene():
    from hinflow.envs.libero_setup import prepare

    prepare()  # the GL platform LIBERO renders with (EGL on llvmpipe), for PyOpenGL
    import mujoco
    from mujoco.egl import GLContext  # not mujoco.GLContext: chosen when mujoco was first imported, maybe GLFW

    gl = GLContext(64, 64)
    gl.make_current()
    model = mujoco.MjModel.from_xml_string(SCENE)
    data = mujoco.MjData(model)
    ctx = SimpleNamespace(con=mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150), scn=mujoco.MjvScene(model, 1000),
                          vopt=mujoco.MjvOption(), pert=mujoco.MjvPerturb(), cam=mujoco.MjvCamera())
    mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, ctx.con)
    yield model, data, ctx
    ctx.con.free()
    gl.free()


def _full(model, data, ctx, cam_id, size, segmentation):
    """MuJoCo's own full pass: (image, z); segmentation as 1 + geom id (0: nothing or a site)."""
    import mujoco

    ctx.cam.type, ctx.cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, cam_id
    mujoco.mjv_updateScene(model, data, ctx.vopt, ctx.pert, ctx.cam, mujoco.mjtCatBit.mjCAT_ALL, ctx.scn)
    for f in (mujoco.mjtRndFlag.mjRND_SEGMENT, mujoco.mjtRndFlag.mjRND_IDCOLOR):
        ctx.scn.flags[f] = int(segmentation)
    vp = mujoco.MjrRect(0, 0, size, size)
    rgb, z = np.empty((size, size, 3), np.uint8), np.empty((size, size), np.float32)
    mujoco.mjr_render(vp, ctx.scn, ctx.con)
    mujoco.mjr_readPixels(rgb, z, vp, ctx.con)
    for f in (mujoco.mjtRndFlag.mjRND_SEGMENT, mujoco.mjtRndFlag.mjRND_IDCOLOR):
        ctx.scn.flags[f] = 0
    if not segmentation:
        return rgb, z
    idx = rgb[..., 0].astype(np.int64) | (rgb[..., 1].astype(np.int64) << 8) | (rgb[..., 2].astype(np.int64) << 16)
    lut = np.zeros(ctx.scn.ngeom + 1, np.int64)
    for i in range(ctx.scn.ngeom):
        g = ctx.scn.geoms[i]
        if g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
            lut[g.segid + 1] = g.objid + 1
    return lut[np.where(idx <= ctx.scn.ngeom, idx, 0)], z


@pytest.mark.parametrize("shadows", [False, True])
def test_culled_layered_passes_equal_full_passes(scene, shadows):
    """With a shadow-casting light the moving geoms' shadows fall on static ones: no static layer then."""
    import mujoco

    from hinflow.envs.mujoco_render import SceneCamera

    model, data, ctx = scene
    model.light_castshadow[0] = shadows
    model.geom_rgba[model.geom("wall").id] = [0.8, 0.3, 0.3, 1]
    cam = model.camera("fixed").id
    rc = SceneCamera(model, data, ctx, cam, 64)
    assert rc.cache_static
    body_of = np.arange(model.ngeom)  # segmentation() maps geoms through this: keep geom ids to compare
    mujoco.mj_forward(model, data)
    view = rc.in_view()
    assert not view[model.geom("behind_camera").id] and view[model.geom("wall").id] and view[model.geom("floor").id]
    drawn, paths = [], []
    pane = model.geom("pane_glass").id
    for step in range(14):
        # Steps 0-3: the cube passes behind the wall's edge and the post, the pane out of view; the wall is
        # recoloured at step 3. From step 4 the pane stands still in view (it joins the layer once at rest) and the
        # cube moves in front of it, then from step 11 behind it: seen through the layer's glass, drawn in full.
        if step < 4:
            data.qpos[:3] = [-0.35 + 0.12 * step, 0.1 - 0.1 * step, 0.3]
        else:
            data.qpos[:3] = [-0.3 + 0.03 * step, -0.45 if step < 11 else 0.05, 0.25]
        data.qpos[7] = 6.0 if step < 4 else 0.1
        if step == 3:
            model.geom_rgba[model.geom("wall").id] = [0.1, 0.1, 0.9, 1]  # a static geom recoloured
        mujoco.mj_forward(model, data)
        before = dict(rc.stats)
        rgb, z = rc.rgb_depth()
        ref_rgb, ref_z = _full(model, data, ctx, cam, 64, False)
        np.testing.assert_array_equal(rgb, ref_rgb, err_msg=f"rgb, step {step}")
        np.testing.assert_array_equal(z, ref_z, err_msg=f"depth, step {step}")
        seg = rc.segmentation(body_of)
        ref_seg, _ = _full(model, data, ctx, cam, 64, True)
        np.testing.assert_array_equal(seg, np.where(ref_seg > 0, ref_seg - 1, 0), err_msg=f"segmentation, step {step}")
        paths.append({k: rc.stats[k] - before[k] for k in before})
        drawn.append(rgb)
    assert len({d.tobytes() for d in drawn}) == len(drawn)  # the scene changed at every step
    layered = [p["layered"] for p in paths]
    if shadows:  # only the segmentation passes (no shadows there) are composited
        assert max(layered) == 1
    else:
        assert layered[:4] == [2, 2, 2, 2] and layered[8:11] == [2, 2, 2]  # incl. the pane in the layer
        assert rc._layers[False].members[pane] or paths[-1]["full"] > 0
        assert all(p["full"] >= 1 for p in paths[11:])  # behind the glass
    assert sum(p["layer_draws"] for p in paths[3:5]) >= 2  # the recoloured wall, then the pane come to rest
