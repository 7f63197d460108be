"""Creating the lab's bodies in a pybullet client: Husky UGVs, pads and plates, obstacles, the UAV."""

from __future__ import annotations

import contextlib
import logging
import math
import os
import pkgutil
import sys
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as pb

from services.sim.config import Obstacle
from services.sim.geometry import yaw_quaternion

log = logging.getLogger("services.sim.world")
PARK_Z = -50.0  # unused pool bodies wait here, out of every camera's view
HUSKY_TOP_M = 0.405  # top of the Husky's base link (pybullet_data husky.urdf, base at z = 0)
HUSKY_HALF_M = (0.505, 0.346)  # half length (bumpers) and half width (wheels) of the Husky
PAD_SIZE_M = 0.50
PATTERNS = ("pad", "decoy_checker", "decoy_ring", "decoy_cross")
FLOOR_HALF_M = 60.0


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence pybullet's C-level prints (URDF warnings, EGL banners) on fd 1: commands that print JSON on stdout
    must print nothing else. They go to stderr instead."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


def load_husky(client: int, i: int) -> int:
    with quiet_stdout():
        uid = pb.loadURDF("husky/husky.urdf", [3.0 * i, 0.0, PARK_Z], physicsClientId=client)
    return int(uid)


def write_quad_obj(folder: Path, name: str, texture_png: str, half_m: float, uv_repeat: float) -> str:
    """A square OBJ + MTL whose material names the texture. Textures reach both renderers this way; the EGL
    plugin ignores `changeVisualShape(textureUniqueId=...)` (bullet3 #3181, #4805)."""
    (folder / f"{name}.mtl").write_text(f"newmtl m\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nmap_Kd {Path(texture_png).name}\n")
    h, r = half_m, uv_repeat
    # Texture v runs down the image: the pattern's top edge lies along +x (the body's forward direction).
    (folder / f"{name}.obj").write_text(
        f"mtllib {name}.mtl\no quad\nv {-h} {-h} 0\nv {h} {-h} 0\nv {h} {h} 0\nv {-h} {h} 0\n"
        f"vt {r} {r}\nvt {r} 0\nvt 0 0\nvt 0 {r}\nvn 0 0 1\nusemtl m\nf 1/1/1 2/2/1 3/3/1\nf 1/1/1 3/3/1 4/4/1\n"
    )
    return str(folder / f"{name}.obj")


def make_quad(client: int, obj_path: str, size_m: float, park_i: int, collide: bool = True) -> int:
    """A flat textured square of side `size_m` (the OBJ is a unit square); its top face is at z = +0.002."""
    vis = pb.createVisualShape(
        pb.GEOM_MESH,
        fileName=obj_path,
        meshScale=[size_m, size_m, 1.0],
        visualFramePosition=[0, 0, 0.002],
        physicsClientId=client,
    )
    h = size_m / 2.0
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[h, h, 0.002], physicsClientId=client) if collide else -1
    uid = pb.createMultiBody(0.0, col, vis, [3.0 * park_i, 3.0, PARK_Z], physicsClientId=client)
    return int(uid)


def make_floor_collider(client: int) -> int:
    """An infinite collision plane at z = 0 with no visual (the floors seen are textured quads)."""
    col = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=client)
    return int(pb.createMultiBody(0.0, col, -1, [0, 0, 0], physicsClientId=client))


def make_obstacle(client: int, o: Obstacle) -> int:
    g = o.grey
    rgba = [g, g, g, 1.0]
    if o.kind == "box":
        half = [o.size[0] / 2, o.size[1] / 2, o.size[2] / 2]
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=client)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=client)
    else:
        col = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=o.size[0], height=o.size[2], physicsClientId=client)
        vis = pb.createVisualShape(
            pb.GEOM_CYLINDER, radius=o.size[0], length=o.size[2], rgbaColor=rgba, physicsClientId=client
        )
    uid = pb.createMultiBody(0.0, col, vis, [o.x, o.y, o.size[2] / 2], yaw_quaternion(o.yaw), physicsClientId=client)
    return int(uid)


def make_uav(client: int, size: tuple[float, float, float]) -> int:
    """Collision box only: the cameras sit on its surface and must not see it."""
    col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[s / 2 for s in size], physicsClientId=client)
    return int(pb.createMultiBody(0.0, col, -1, [0, 0, 1], physicsClientId=client))


def box_corners(x: float, y: float, yaw: float, half: tuple[float, float], z0: float, z1: float) -> np.ndarray:
    """The 8 corners of an upright box (for projecting a body's extent into an image)."""
    c, s = math.cos(yaw), math.sin(yaw)
    pts = []
    for dx in (-half[0], half[0]):
        for dy in (-half[1], half[1]):
            for z in (z0, z1):
                pts.append([x + c * dx - s * dy, y + s * dx + c * dy, z])
    return np.asarray(pts, np.float64)


def load_renderer(client: int, want: str) -> str:
    """'egl' when the EGL plugin loads (Mesa llvmpipe on a CPU machine), else 'tiny' (unless 'egl' was demanded)."""
    if want in ("auto", "egl"):
        egl = pkgutil.get_loader("eglRenderer")
        plugin = -1
        if egl is not None:
            plugin = pb.loadPlugin(egl.get_filename(), "_eglRendererPlugin", physicsClientId=client)  # type: ignore[attr-defined]
        if plugin >= 0:
            log.info("sim renderer: EGL plugin (hardware OpenGL path)")
            return "egl"
        if want == "egl":
            raise RuntimeError("the EGL renderer plugin did not load (renderer='egl' was asked for)")
        log.warning("EGL renderer plugin did not load; falling back to TinyRenderer")
    log.info("sim renderer: TinyRenderer")
    return "tiny"
