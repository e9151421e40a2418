"""Light visual meshes for ManiSkill's `panda_wristcam` robot.

Why: rendering on CPU (lavapipe) is triangle-bound. The stock robot carries a 425k-triangle RealSense mesh and
135k triangles of links, which caps both-camera rendering at ~2 steps/s. This module writes a copy of the robot
URDF whose *visual* meshes are decimated (the camera becomes a box of its collision size); kinematics,
collision shapes and the camera mount are untouched. The simulation is close to the stock robot's but not
bit-identical: over full scripted episodes the TCP stays within 0.04 mm of the stock path on PlaceSphere and
PokeCube, and up to 7.2 mm on PullCubeTool once the tool's contacts amplify the difference, with the same
outcomes (scripts/sim_reproducibility.py, docs/reliability.md).

The build is deterministic and takes a few seconds; it runs once per machine into the cache directory
(`$HINFLOW_CACHE`, default `~/.cache/hinflow`). `python -m hinflow.envs.light_panda` builds it explicitly.
"""
from __future__ import annotations

import fcntl
import os
import re
import shutil
from pathlib import Path

import numpy as np

# Fraction of triangles kept per link mesh: 0.15 takes 135k -> ~21k triangles, visually identical at 128 px.
KEEP_FRACTION = 0.15
BUILD_VERSION = "3"  # bump when the recipe changes so stale caches are rebuilt


def cache_dir() -> Path:
    return Path(os.environ.get("HINFLOW_CACHE", Path.home() / ".cache" / "hinflow"))


def _stock_panda_dir() -> Path:
    from mani_skill import PACKAGE_ASSET_DIR

    return Path(PACKAGE_ASSET_DIR) / "robots" / "panda"


def _decimate_glb(src: Path, dst: Path, keep: float) -> None:
    """Decimate every geometry of a glTF scene, keeping each part's material (count them with triangle_count)."""
    import fast_simplification
    import trimesh

    scene = trimesh.load(src, force="scene")
    out = trimesh.Scene()
    for name, geom in scene.geometry.items():
        material = getattr(geom.visual, "material", None)
        geom = geom.copy()
        # Without merging, glTF meshes are split at UV seams and decimation leaves "dust" of loose triangles.
        geom.merge_vertices(merge_tex=True, merge_norm=True)
        if len(geom.faces) > 1000:  # small parts (the fingers, huge in the wrist view) stay exact
            v, f = fast_simplification.simplify(
                np.asarray(geom.vertices, np.float32), np.asarray(geom.faces, np.int64), target_reduction=1 - keep
            )
            geom = trimesh.Trimesh(v, f, process=False)
        # Split vertices at creases so flat faces shade flat and curved ones smooth, as in the stock meshes.
        geom = trimesh.graph.smooth_shade(geom, angle=np.radians(30))
        if material is None:
            material = trimesh.visual.material.PBRMaterial(baseColorFactor=[200, 200, 200, 255])
        geom.visual = trimesh.visual.TextureVisuals(material=material)
        for node in scene.graph.geometry_nodes.get(name, [name]):
            transform = scene.graph.get(node)[0] if node in scene.graph.nodes else None
            out.add_geometry(geom, node_name=node, geom_name=name, transform=transform)
    out.export(dst)


def build(out_dir: Path | None = None, keep: float = KEEP_FRACTION) -> Path:
    """Write the light robot into `out_dir` and return the URDF path."""
    src_dir = _stock_panda_dir()
    out_dir = Path(out_dir or cache_dir() / f"panda_light_v{BUILD_VERSION}")
    urdf_out = out_dir / "panda_v3_light.urdf"
    if urdf_out.exists():
        return urdf_out
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / ".lock", "w") as lock:  # several env workers may start at once
        fcntl.flock(lock, fcntl.LOCK_EX)
        if urdf_out.exists():
            return urdf_out
        tmp = out_dir / "tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        (tmp / "visual").mkdir(parents=True)
        for glb in sorted((src_dir / "franka_description" / "meshes" / "visual").glob("*.glb")):
            _decimate_glb(glb, tmp / "visual" / glb.name, keep)
        # Collision meshes are linked, not copied: the collision geometry is the stock robot's file for file.
        os.symlink(src_dir / "franka_description" / "meshes" / "collision", tmp / "collision")
        urdf = (src_dir / "panda_v3.urdf").read_text()
        urdf = urdf.replace("franka_description/meshes/visual/", "visual/")
        urdf = urdf.replace("franka_description/meshes/collision/", "collision/")
        # The RealSense visual (425k triangles) becomes a box the size of its collision shape.
        urdf, n = re.subn(
            r'<origin rpy="1.5707963267948966 0 1.5707963267948966" xyz="0 -0.02 0"/>\s*<geometry>\s*'
            r'<mesh filename="realsense2_description/meshes/d415.stl"/>\s*</geometry>',
            '<origin rpy="0 0 0" xyz="-0.0125 -0.02 0"/><geometry><box size="0.02005 0.099 0.023"/></geometry>',
            urdf,
        )
        if n != 1:
            raise RuntimeError("panda_v3.urdf changed upstream: could not find the RealSense visual to replace")
        (tmp / urdf_out.name).write_text(urdf)
        for item in tmp.iterdir():
            os.replace(item, out_dir / item.name)
        tmp.rmdir()
    return urdf_out


def register_light_panda(urdf_path: Path | None = None) -> None:
    """Re-register uid `panda_wristcam` with the light URDF.

    The uid itself is overridden (not a new uid) because ManiSkill's TableSceneBuilder only initialises the
    robot's rest pose for uids it knows; a new uid would start at qpos = 0.
    """
    from mani_skill.agents.registration import REGISTERED_AGENTS, register_agent
    from mani_skill.agents.robots.panda.panda_wristcam import PandaWristCam

    urdf_path = str(urdf_path or build())
    current = REGISTERED_AGENTS.get("panda_wristcam")
    if current is not None and getattr(current.agent_cls, "urdf_path", None) == urdf_path:
        return

    class LightPandaWristCam(PandaWristCam):
        uid = "panda_wristcam"

    LightPandaWristCam.urdf_path = urdf_path
    register_agent(override=True)(LightPandaWristCam)


def register_stock_panda() -> None:
    """Undo `register_light_panda` (for side-by-side comparisons with the original meshes)."""
    from mani_skill.agents.registration import REGISTERED_AGENTS, register_agent
    from mani_skill.agents.robots.panda.panda_wristcam import PandaWristCam

    if REGISTERED_AGENTS["panda_wristcam"].agent_cls is not PandaWristCam:
        register_agent(override=True)(PandaWristCam)


def triangle_count(urdf_dir: Path) -> int:
    import trimesh

    return sum(len(g.faces) for f in sorted(Path(urdf_dir).glob("visual/*.glb"))
               for g in trimesh.load(f, force="scene").geometry.values())


if __name__ == "__main__":
    print(build())
