"""Lighter visual meshes for MuJoCo scenes, in memory, before the render context is built.

Why: LIBERO scenes carry ~400k triangles (the basket alone 66k, the kitchen backdrop 70k) and CPU rendering
(llvmpipe) is triangle-bound: each camera pass costs tens of milliseconds. Meshes that only render (no
collision: contype = conaffinity = 0) are decimated with quadric edge collapse (fast-simplification), keeping
`keep` of their faces. The kept faces reference the mesh's *original* vertices (each collapsed cluster is
represented by one of its vertices), so vertex, normal and texture arrays stay as compiled and only the face
lists shrink: no asset copies, physics and collision untouched, deterministic.
"""
from __future__ import annotations

import numpy as np

MESH = 7  # mjGEOM_MESH


def visual_only_meshes(model) -> list[int]:
    """Mesh ids that no colliding geom uses, nor any geom of the static world body (large smooth backdrops are
    where decimated shading shows most, and they do not move)."""
    is_mesh = model.geom_type == MESH
    colliding = is_mesh & ((model.geom_contype != 0) | (model.geom_conaffinity != 0))
    static = is_mesh & (model.geom_bodyid == 0)
    used = set(model.geom_dataid[is_mesh].tolist())
    return sorted(used - set(model.geom_dataid[colliding | static].tolist()))


def decimate_visual_meshes(model, keep: float = 0.25, min_faces: int = 2000) -> dict:
    """Shrink, in place, every visual-only mesh with more than `min_faces` faces to ~`keep` of them.
    Returns {"faces_before", "faces_after", "meshes"} over the whole model."""
    import fast_simplification

    before = int(model.mesh_facenum.sum())
    touched = 0
    for i in visual_only_meshes(model):
        n = int(model.mesh_facenum[i])
        if n <= min_faces:
            continue
        fa, va, nv = int(model.mesh_faceadr[i]), int(model.mesh_vertadr[i]), int(model.mesh_vertnum[i])
        faces = np.asarray(model.mesh_face[fa:fa + n], np.int64)  # indices are local to the mesh
        verts = np.asarray(model.mesh_vert[va:va + nv], np.float32)
        # Textured meshes are split into separate vertices along UV seams: weld by position first, or the
        # simplifier sees loose patches and eats their borders.
        _, weld, welded_of = np.unique(np.round(verts, 6), axis=0, return_index=True, return_inverse=True)
        welded_of = welded_of.reshape(-1)
        wv, wf = verts[weld], welded_of[faces]
        _, new_faces, collapses = fast_simplification.simplify(wv, wf, 1.0 - keep, return_collapses=True)
        _, _, to_new = fast_simplification.replay_simplification(wv, wf, collapses)
        rep = np.empty(int(to_new.max()) + 1, np.int64)
        rep[to_new[::-1]] = weld[np.arange(len(wv))[::-1]]  # each new vertex -> one original vertex it absorbed
        kept = rep[new_faces]
        kept = kept[(kept[:, 0] != kept[:, 1]) & (kept[:, 1] != kept[:, 2]) & (kept[:, 0] != kept[:, 2])]
        k = len(kept)
        if k == 0 or k >= n:
            continue
        # Per-corner normal and texture-coordinate indices: take those the vertex had in an original face.
        for arr in ("mesh_facenormal", "mesh_facetexcoord"):
            corner = np.asarray(getattr(model, arr)[fa:fa + n], np.int64)
            if arr == "mesh_facetexcoord" and model.mesh_texcoordnum[i] == 0:
                continue
            per_vertex = np.zeros(nv, np.int64)
            per_vertex[faces.ravel()] = corner.ravel()
            getattr(model, arr)[fa:fa + k] = per_vertex[kept]
        model.mesh_face[fa:fa + k] = kept
        model.mesh_facenum[i] = k
        touched += 1
    return {"faces_before": before, "faces_after": int(model.mesh_facenum.sum()), "meshes": touched}
