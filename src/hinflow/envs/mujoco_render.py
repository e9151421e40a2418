"""Camera passes over a MuJoCo scene that draw only what can reach the picture, with the same pixels as a full pass.

Why: on llvmpipe a pass costs ~0.1 us per triangle drawn, and a LIBERO scene sends 160k-270k triangles through
each of the four passes of a step (two cameras, each RGB + depth and segmentation). Two exact savings:

- **Frustum culling.** A geom whose bounding sphere lies wholly outside the camera's view volume adds no pixel;
  it is left out of the scene before drawing (LIBERO's wrist camera meets 38-76 % of its scene's triangles).
- **A cached layer of what does not move, for cameras fixed in the world.** Geoms of bodies welded to the world
  (backdrops, tables, fixtures) and geoms at rest (objects lying where they were put: their float32 poses, all
  that the renderer reads, stay bit-identical from step to step) look the same from a fixed camera at every step:
  they are drawn once into a layer and each pass draws only the other geoms, the nearer fragment of the two
  winning per pixel, as the depth test of a full pass decides (ties: see `_pass`). The layer is redrawn when one
  of its geoms, its colour, a light or the camera has changed, and to take in geoms come to rest. Exact for
  geometry without shadows or mirrors, which is what LIBERO's scenes hold (their lights cast no shadow).
  Transparent geoms blend over what lies behind them: a pass with one in view outside the layer, or with a
  fragment of the other geoms behind one in the layer, is drawn in full (culled), as is an RGB pass under a
  shadow-casting light or in a scene with a mirror.

Segmentation passes are composited the same way, by their own depths: sites (invisible in RGB, opaque in
segmentation, where they show as background) are in the layer or not as geoms are, by whether they move.

`tests/test_mujoco_render.py` and `tests/test_libero.py` check the passes against full ones, pixel for pixel.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

HIDDEN_GROUP = 5  # a geom group no scene option shows: geoms moved there are left out of the scene
MESH = 7  # mjGEOM_MESH
STILL_PASSES = 6  # passes in a row with the same pose before a geom joins the layer (~3 steps of both passes)
MIN_GAIN_FACES = 2000  # a valid layer is redrawn to take in geoms come to rest only when they bring this many


@dataclass
class _Layer:
    image: np.ndarray  # RGB, or 1 + geom id for segmentation
    z: np.ndarray
    members: np.ndarray  # (ngeom,) bool: the geoms drawn into it
    sites: np.ndarray  # (nsite,) bool: the sites drawn into it
    key: tuple  # what its pixels depend on (SceneCamera._key)
    glass: np.ndarray | None  # z of its transparent geoms drawn alone as if opaque (1: none there)
    empty: np.ndarray | float  # z where a pass draws no geom: 1, or in RGB the skybox's


class SceneCamera:
    """Exact, cheaper passes of one camera of the model: culled always, composited over a layer where the camera
    is fixed in the world (`cache_static`). Images are returned as MuJoCo reads them (bottom row first); depth is
    the raw z-buffer in [0, 1] (1 = nothing hit). `stats` counts passes composited, drawn in full, layers drawn."""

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
        mesh_faces = np.r_[model.mesh_facenum, 0]  # [-1]: geoms without a mesh
        self._faces = np.where(model.geom_type == MESH, mesh_faces[model.geom_dataid], 12)
        fixed_camera = static_body[model.cam_bodyid[self.cam_id]] and model.cam_mode[self.cam_id] == 0
        # MuJoCo mirrors the scene in reflective planes and boxes: a mirror in one layer would miss the other's geoms.
        reflective = np.where(model.geom_matid >= 0, model.mat_reflectance[np.maximum(model.geom_matid, 0)], 0) > 0
        self._mirror = bool((self._shown & reflective & np.isin(model.geom_type, [0, 6])).any())
        self.cache_static = bool(cache_static and fixed_camera)
        self._layers: dict[bool, _Layer] = {}  # segmentation? -> its layer
        self._pose = self._site_pose = None  # (ngeom | nsite, 12) float32 poses at the last pass
        self._still = np.zeros(model.ngeom, np.int64)  # passes in a row each geom's pose has stayed the same
        self._site_still = np.zeros(model.nsite, np.int64)
        self._vp = mujoco.MjrRect(0, 0, self.size, self.size)
        self.stats = {"layered": 0, "full": 0, "layer_draws": 0}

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
    def _track_rest(self) -> None:
        """Count, per geom, the passes in a row its pose has stayed bit-identical at the precision MuJoCo's scene
        holds (float32)."""
        d = self.d
        pose = np.concatenate([d.geom_xpos.astype(np.float32), d.geom_xmat.astype(np.float32)], 1)
        site = np.concatenate([d.site_xpos.astype(np.float32), d.site_xmat.astype(np.float32)], 1)
        if self._pose is not None:
            self._still = np.where((pose == self._pose).all(1), self._still + 1, 0)
            self._site_still = np.where((site == self._site_pose).all(1), self._site_still + 1, 0)
        self._pose, self._site_pose = pose, site

    def _layered(self, segmentation: bool) -> bool:
        """Whether passes may be composited over a layer at all (see the module's docstring)."""
        if not self.cache_static:
            return False
        if segmentation:  # no lighting or mirrors in segmentation passes
            return True
        flags, m = self.ctx.scn.flags, self.m
        shadows = flags[mujoco.mjtRndFlag.mjRND_SHADOW] and (m.light_castshadow & m.light_active).any()
        mirrors = flags[mujoco.mjtRndFlag.mjRND_REFLECTION] and self._mirror
        return not (shadows or mirrors)

    def _full(self, view: np.ndarray, segmentation: bool):
        self.stats["full"] += 1
        self._update(view)
        return self._draw(segmentation)

    def _pass(self, segmentation: bool):
        """One pass as a full one would draw it: culled, and composited over the layer where it may be."""
        self._track_rest()
        view = self.in_view()
        if not self._layered(segmentation):
            return self._full(view, segmentation)
        layer = self._layer(segmentation)
        if (self._transparent & view & ~layer.members).any():
            return self._full(view, segmentation)  # it would blend over the other geoms only
        self._update(view & ~layer.members, ~layer.sites)
        img, z = self._draw(segmentation)
        if layer.glass is not None and ((z < layer.empty) & (z >= layer.glass)).any():
            return self._full(view, segmentation)  # seen through the layer's glass: blended in a full pass
        self.stats["layered"] += 1
        img0, z0 = layer.image, layer.z
        # MuJoCo's depth test (LESS) keeps the first fragment drawn at a depth, and a pass draws the scene's geoms in
        # model order, then its sites. In segmentation both fragments are known: the geom of lower id wins a tie,
        # and a geom wins over a site (0). RGB cannot tell: the layer wins, its static geoms mostly coming first (no
        # tie of an RGB fragment was seen over the four tasks' measurements; ties show with sites, never drawn in RGB).
        layer_wins = z0 < z
        if segmentation:
            tie = (z0 == z) & (z < 1)
            img[tie] = np.where((img0[tie] > 0) & (img[tie] > 0), np.minimum(img0[tie], img[tie]),
                                np.maximum(img0[tie], img[tie]))
        else:
            layer_wins |= z0 == z
        img[layer_wins] = img0[layer_wins]
        z[layer_wins] = z0[layer_wins]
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

    def _key(self, members: np.ndarray, sites: np.ndarray) -> tuple:
        """What a layer of `members` and `sites` looks like besides its meshes: their float32 poses and colours (and
        the materials'), the camera, the lights (LIBERO's object states may switch a light)."""
        m, d = self.m, self.d
        return (self._pose[members].copy(), self._site_pose[sites].copy(), m.geom_rgba[members].copy(),
                m.site_rgba[sites].copy(), m.mat_rgba.copy(),
                d.cam_xpos[self.cam_id].copy(), d.cam_xmat[self.cam_id].copy(), d.light_xpos.copy(),
                d.light_xdir.copy(), m.light_active.copy())

    def _layer(self, segmentation: bool) -> _Layer:
        """The pass's layer: kept while it is what a draw now would give, unless geoms come to rest since would
        bring MIN_GAIN_FACES or a transparent geom; else redrawn with the geoms welded to the world or at rest now."""
        want = self._static | (self._shown & (self._still >= STILL_PASSES))
        sites = self._static_site | (self._site_still >= STILL_PASSES)  # sites show in segmentation passes
        layer = self._layers.get(segmentation)
        if layer is not None and all(np.array_equal(a, b) for a, b in zip(self._key(layer.members, layer.sites),
                                                                          layer.key)):
            new = want & ~layer.members  # a transparent one outside the layer makes every pass a full one
            if self._faces[new].sum() < MIN_GAIN_FACES and not (self._transparent & new).any():
                return layer
        self.stats["layer_draws"] += 1
        self._update(want, sites)  # the whole layer, culling aside: it is drawn once
        img, z = self._draw(segmentation)
        glass, empty = None, 1.0
        if (self._transparent & want).any():
            glass = self._opaque_depth(self._transparent & want)
            if not segmentation:  # the skybox is drawn at a depth: where only it is, nothing lies behind the glass
                self._update(np.zeros_like(want), np.zeros_like(sites))
                empty = self._draw(False)[1]
        layer = self._layers[segmentation] = _Layer(img, z, want, sites, self._key(want, sites), glass, empty)
        return layer

    def _opaque_depth(self, geoms: np.ndarray) -> np.ndarray:
        """z of `geoms` drawn alone as if opaque: where a transparent geom of the layer lies, and how near."""
        m = self.m
        rgba, mat = m.geom_rgba.copy(), m.mat_rgba.copy()
        try:
            m.geom_rgba[geoms, 3] = 1
            mats = m.geom_matid[geoms]
            m.mat_rgba[mats[mats >= 0], 3] = 1
            self._update(geoms, np.zeros(m.nsite, bool))
            _, z = self._draw(True)
        finally:
            m.geom_rgba[:] = rgba
            m.mat_rgba[:] = mat
        return z
