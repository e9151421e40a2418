"""Camera passes over a MuJoCo scene that draw only what can reach the picture, with the same pixels as a full pass.

Why: on llvmpipe a pass costs ~0.1 us per triangle drawn, and a LIBERO scene sends 160k-250k triangles through
each of the four passes of a step (two cameras, each RGB + depth and segmentation). Two exact savings:

- **Frustum culling.** A geom whose bounding sphere lies wholly outside the camera's view volume adds no pixel;
  it is left out of the scene before drawing (LIBERO's wrist camera meets 38-76 % of its scene's triangles).
- **A cached static layer for cameras fixed in the world.** Geoms of bodies welded to the world (backdrops,
  tables, fixtures) look the same from a fixed camera at every step: they are drawn once into an RGB + depth
  layer and each step draws only the moving geoms, the nearer fragment of the two winning per pixel, as the
  depth test of a full pass decides (ties: see `_pass`). Exact for opaque geometry without shadows or mirrors, which is what LIBERO's
  scenes hold (their lights cast no shadow); a pass with a transparent moving geom in view, or an RGB pass with a
  shadow-casting light or a mirroring static geom, falls back to the full (culled) pass, and the layer is redrawn
  whenever a static geom, its colour, a light or the camera has changed.

Segmentation passes are composited the same way, by their own depths: sites (invisible in RGB, opaque in
segmentation, where they show as background) are split into the two layers with their bodies as geoms are.

`tests/test_mujoco_render.py` and `tests/test_libero.py` check the passes against full ones, pixel for pixel.
"""
from __future__ import annotations

import mujoco
import numpy as np

HIDDEN_GROUP = 5  # a geom group no scene option shows: geoms moved there are left out of the scene


class SceneCamera:
    """Exact, cheaper passes of one fixed-mode camera. Images are returned as MuJoCo reads them (bottom row first);
    depth is the raw z-buffer in [0, 1] (1 = nothing hit)."""

    def __init__(self, model, data, ctx, cam_id: int, size: int, cull: bool = True, cache_static: bool = True):
        self.m, self.d, self.ctx, self.cam_id, self.size = model, data, ctx, int(cam_id), int(size)
        self.cull = cull
        self._groups, self._site_groups = model.geom_group.copy(), model.site_group.copy()
        shown = np.asarray(ctx.vopt.geomgroup, bool)
        self._shown = shown[np.clip(self._groups, 0, len(shown) - 1)] & (self._groups < len(shown))
        static_body = model.body_weldid == 0
        self._static = self._shown & static_body[model.geom_bodyid]
        self._static_site = static_body[model.site_bodyid]
        rgba = np.where(model.geom_matid[:, None] >= 0, model.mat_rgba[np.maximum(model.geom_matid, 0)],
                        model.geom_rgba)
        self._transparent = self._shown & (rgba[:, 3] > 0) & (rgba[:, 3] < 1)
        fixed_camera = static_body[model.cam_bodyid[self.cam_id]] and model.cam_mode[self.cam_id] == 0
        # MuJoCo mirrors the scene in reflective planes and boxes: a static mirror would show moving geoms.
        reflective = np.where(model.geom_matid >= 0, model.mat_reflectance[np.maximum(model.geom_matid, 0)], 0) > 0
        self._static_mirror = bool((self._static & reflective & np.isin(model.geom_type, [0, 6])).any())
        # A transparent static geom would blend over the background of the static layer alone.
        self.cache_static = bool(cache_static and fixed_camera and not self._transparent[self._static].any())
        self._layers = {}  # segmentation? -> (image, z, the state it was drawn in: see _static_layer)
        self._vp = mujoco.MjrRect(0, 0, self.size, self.size)

    # -- scene selection --------------------------------------------------------------------------
    def in_view(self) -> np.ndarray:
        """(ngeom,) bool: the geom's bounding sphere meets the view volume's side planes and lies in front."""
        m, d = self.m, self.d
        if not self.cull:
            return np.ones(m.ngeom, bool)
        rot = d.cam_xmat[self.cam_id].reshape(3, 3)  # camera -> world; the camera looks along its -z
        rel = (d.geom_xpos - d.cam_xpos[self.cam_id]) @ rot
        t = np.tan(np.radians(m.cam_fovy[self.cam_id]) / 2)  # square images: the same half-angle both ways
        z, r = -rel[:, 2], m.geom_rbound * (1 + 1e-6) + 1e-9
        c = np.sqrt(1 + t * t)  # |n| of the side planes x = +-t z, so r * c is the sphere's reach across them
        ok = z + r > 0
        for ax in (0, 1):
            ok &= (np.abs(rel[:, ax]) - t * z) <= r * c
        return ok | (m.geom_rbound == 0)  # rbound 0: infinite planes, always drawn

    def _update(self, keep: np.ndarray, sites: np.ndarray | None = None) -> None:
        """The scene of the geoms in `keep` and the sites in `sites` (all sites if None)."""
        ctx, m = self.ctx, self.m
        ctx.cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        ctx.cam.fixedcamid = self.cam_id
        m.geom_group[:] = np.where(keep, self._groups, HIDDEN_GROUP)
        if sites is not None:
            m.site_group[:] = np.where(sites, self._site_groups, HIDDEN_GROUP)
        try:
            mujoco.mjv_updateScene(m, self.d, ctx.vopt, ctx.pert, ctx.cam, mujoco.mjtCatBit.mjCAT_ALL, ctx.scn)
        finally:
            m.geom_group[:] = self._groups
            m.site_group[:] = self._site_groups

    def _draw(self, segmentation: bool):
        """(image, z) of the current scene. The image is RGB, or for segmentation 1 + the id of the model geom
        drawn at each pixel (0: nothing, or a site), which unlike MuJoCo's colours means the same in every scene."""
        scn, s = self.ctx.scn, self.size
        rgb = np.empty((s, s, 3), np.uint8)
        z = np.empty((s, s), np.float32)
        flags = (mujoco.mjtRndFlag.mjRND_SEGMENT, mujoco.mjtRndFlag.mjRND_IDCOLOR)
        for f in flags:
            scn.flags[f] = int(segmentation)
        try:
            mujoco.mjr_render(self._vp, scn, self.ctx.con)
            mujoco.mjr_readPixels(rgb, z, self._vp, self.ctx.con)
        finally:
            for f in flags:
                scn.flags[f] = 0
        if not segmentation:
            return rgb, z
        # MuJoCo colours a segmentation pixel with 1 + the index of the drawn object in this scene.
        lut = np.zeros(scn.ngeom + 1, np.int32)
        for i in range(scn.ngeom):
            g = scn.geoms[i]
            if g.segid != -1 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[g.segid + 1] = g.objid + 1
        idx = rgb[..., 0].astype(np.int32) | (rgb[..., 1].astype(np.int32) << 8) | (rgb[..., 2].astype(np.int32) << 16)
        return lut[np.where(idx <= scn.ngeom, idx, 0)], z

    # -- passes -----------------------------------------------------------------------------------
    def _layered(self, view: np.ndarray, segmentation: bool) -> bool:
        """Whether this pass may be composited over the static layer (see the module's docstring)."""
        if not self.cache_static or (self._transparent & view & ~self._static).any():
            return False  # transparent geoms are drawn last over what lies behind them, in segmentation passes too
        if segmentation:  # no lighting or mirrors in segmentation passes
            return True
        flags, m = self.ctx.scn.flags, self.m
        shadows = flags[mujoco.mjtRndFlag.mjRND_SHADOW] and (m.light_castshadow & m.light_active).any()
        mirrors = flags[mujoco.mjtRndFlag.mjRND_REFLECTION] and self._static_mirror
        return not (shadows or mirrors)

    def _pass(self, segmentation: bool):
        """One pass as a full one would draw it: culled, and composited over the static layer where it may be."""
        view = self.in_view()
        if not self._layered(view, segmentation):
            self._update(view)
            return self._draw(segmentation)
        img0, z0 = self._static_layer(segmentation)
        self._update(view & ~self._static, ~self._static_site)
        img, z = self._draw(segmentation)
        # MuJoCo's depth test (LESS) keeps the first fragment drawn at a depth, and a pass draws the scene's geoms in
        # model order, then its sites. In segmentation both fragments are known: the geom of lower id wins a tie,
        # and a geom wins over a site (0). RGB cannot tell: the static layer wins, its geoms mostly coming first (no
        # tie of an RGB fragment was seen in 3,600 steps over the four tasks; ties show with sites, never drawn in RGB).
        static_wins = z0 < z
        if segmentation:
            tie = (z0 == z) & (z < 1)
            img[tie] = np.where((img0[tie] > 0) & (img[tie] > 0), np.minimum(img0[tie], img[tie]),
                                np.maximum(img0[tie], img[tie]))
        else:
            static_wins |= z0 == z
        img[static_wins] = img0[static_wins]
        z[static_wins] = z0[static_wins]
        return img, z

    def rgb_depth(self) -> tuple[np.ndarray, np.ndarray]:
        """(H, W, 3) uint8 and (H, W) float32 z-buffer, as one full pass of the whole scene would give."""
        return self._pass(False)

    def segmentation(self, geom_body: np.ndarray) -> np.ndarray:
        """(H, W) int32 body id per pixel; 0 where no geom was drawn (nothing, or a site)."""
        geom1, _ = self._pass(True)
        lut = np.zeros(len(geom_body) + 1, np.int32)
        lut[1:] = geom_body
        return lut[geom1]

    def _static_layer(self, segmentation: bool):
        m, d, st = self.m, self.d, self._static
        # What the static layer's pixels depend on besides the geometry: its geoms' poses and colours, the camera,
        # the lights (LIBERO's object states may switch a light).
        pose = (d.geom_xpos[st].copy(), d.geom_xmat[st].copy(), m.geom_rgba[st].copy(), d.cam_xpos[self.cam_id].copy(),
                d.cam_xmat[self.cam_id].copy(), d.light_xpos.copy(), d.light_xdir.copy(), m.light_active.copy())
        layer = self._layers.get(segmentation)
        if layer is None or not all(np.array_equal(a, b) for a, b in zip(pose, layer[2])):
            self._update(st, self._static_site)  # the whole static layer, culling aside: it is drawn once
            layer = self._layers[segmentation] = (*self._draw(segmentation), pose)
        return layer[0], layer[1]
