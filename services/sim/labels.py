"""Per-body visible boxes from the segmentation mask, with occlusion and cut-off flags.

A box is the exact extent of the body's visible pixels (x2/y2 exclusive). A UGV's box includes its pad. Occlusion
is checked only when a body nearer to the camera overlaps a UGV's projected extent; then `visible_frac` is visible
pixels over the pixels it would cover unoccluded (1.0 when nothing can hide it). `occlusion="render"` measures the
unoccluded count exactly with a second, small segmentation render with everything else moved away;
`occlusion="hull"` (default: a render costs as much as the frame) counts the pixels of the UGV's projected box
hull that show a nearer body — a slight over-estimate of what is hidden. With `amodal_boxes` each UGV also gets
the box it would have with nothing in front (`amodal`): a second, full-size render of it alone when something
can hide it, the visible box otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import pybullet as pb
from numpy.typing import NDArray

from services.sim.bodies import HUSKY_HALF_M, HUSKY_TOP_M, box_corners
from services.sim.geometry import project

if TYPE_CHECKING:
    from services.sim.world import Camera, World


@dataclass(frozen=True)
class VisibleBox:
    name: str  # "ugv0", "pad0", "obstacle1", "plate0"
    kind: str  # "ugv" | "pad" | "obstacle" | "plate"
    x1: int
    y1: int
    x2: int
    y2: int
    pixels: int
    visible_frac: float = 1.0
    cut_off: bool = False  # touches the image border: part of the body is outside the view
    occluded: bool = False  # visible_frac below the world's occlusion threshold
    amodal: tuple[int, int, int, int] | None = None  # UGVs, with `amodal_boxes`: the extent were nothing in front

    @property
    def flagged(self) -> bool:
        """Heavily occluded or cut off: left out of the heading tables, still labelled for the detector."""
        return self.occluded or self.cut_off

    @property
    def xyxy(self) -> tuple[int, int, int, int]:
        return self.x1, self.y1, self.x2, self.y2


def _per_uid(seg: NDArray[np.int32], floor_max: int) -> dict[int, tuple[int, int, int, int, int]]:
    """uid -> (x1, y1, x2, y2, pixels) for every non-floor body in the mask."""
    ys, xs = np.nonzero(seg > floor_max)
    if ys.size == 0:
        return {}
    ids = seg[ys, xs]
    order = np.argsort(ids, kind="stable")
    ids, ys, xs = ids[order], ys[order], xs[order]
    uniq, start, counts = np.unique(ids, return_index=True, return_counts=True)
    out = {}
    for uid, s, n in zip(uniq.tolist(), start.tolist(), counts.tolist(), strict=True):
        sy, sx = ys[s : s + n], xs[s : s + n]
        out[uid] = (int(sx.min()), int(sy.min()), int(sx.max()) + 1, int(sy.max()) + 1, int(n))
    return out


def _union(stats: list[tuple[int, int, int, int, int]]) -> tuple[int, int, int, int, int]:
    return (
        min(s[0] for s in stats),
        min(s[1] for s in stats),
        max(s[2] for s in stats),
        max(s[3] for s in stats),
        sum(s[4] for s in stats),
    )


def _extent(world: World, uid: int) -> NDArray[np.float64]:
    """World-frame corners of a body's extent (a Husky's from its pose, others from pybullet's AABB)."""
    pos, orn = pb.getBasePositionAndOrientation(uid, physicsClientId=world.client)
    if world.kinds.get(uid) == "ugv":
        from services.sim.geometry import quaternion_yaw

        return box_corners(pos[0], pos[1], quaternion_yaw(orn), HUSKY_HALF_M, 0.0, HUSKY_TOP_M + 0.01)
    lo, hi = pb.getAABB(uid, -1, physicsClientId=world.client)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def _rect(world: World, camera: Camera, uid: int, pose: Any) -> tuple[float, float, float, float, float]:
    """Projected extent (u1, v1, u2, v2) and distance from the camera; the whole plane when behind it."""
    pts = _extent(world, uid)
    uv = project(pts, pose, world.camera_config(camera))
    dist = float(np.linalg.norm(pts.mean(axis=0) - pose.eye))
    if np.isnan(uv).any():
        return -1e9, -1e9, 1e9, 1e9, dist
    return float(uv[:, 0].min()), float(uv[:, 1].min()), float(uv[:, 0].max()), float(uv[:, 1].max()), dist


def _nearer_overlapping(world: World, camera: Camera, uids: list[int], pose: Any) -> list[int]:
    """Bodies nearer to the camera than the UGV whose projected extent overlaps the UGV's: what can hide it."""
    mine = _rect(world, camera, uids[0], pose)
    out = []
    for other in world.movable():
        if other in uids or world.kinds.get(other) == "plate":
            continue
        r = _rect(world, camera, other, pose)
        overlap = r[0] < mine[2] and mine[0] < r[2] and r[1] < mine[3] and mine[1] < r[3]
        if overlap and r[4] < mine[4] + 1.0:
            out.append(other)
    return out


def _hull_hidden(
    world: World, camera: Camera, uid: int, occluders: list[int], seg: NDArray[np.int32], pose: Any
) -> int:
    """Pixels of the UGV's projected hull (its box corners) that show a nearer body: the hidden part, without a
    second render. Slightly over-counts (the hull is a little larger than the Husky's silhouette)."""
    uv = project(_extent(world, uid), pose, world.camera_config(camera))
    if np.isnan(uv).any():
        return 0
    h, w = seg.shape
    x0, y0 = max(0, int(np.floor(uv[:, 0].min()))), max(0, int(np.floor(uv[:, 1].min())))
    x1, y1 = min(w, int(np.ceil(uv[:, 0].max())) + 1), min(h, int(np.ceil(uv[:, 1].max())) + 1)
    if x1 <= x0 or y1 <= y0:
        return 0
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    hull = cv2.convexHull((uv - [x0, y0]).astype(np.float32)).round().astype(np.int32)
    cv2.fillConvexPoly(mask, hull, 1)
    return int((np.isin(seg[y0:y1, x0:x1], occluders) & (mask > 0)).sum())


def _amodal(
    world: World, camera: Camera, uids: list[int], visible: tuple[int, int, int, int]
) -> tuple[int, int, int, int]:
    """The box of `uids` rendered alone at full size (what hides them moved away), never smaller than the visible
    box; clipped to the image like every label."""
    ys, xs = np.nonzero(world.isolated_mask(camera, uids, 1.0))
    if ys.size == 0:
        return visible
    return (
        min(visible[0], int(xs.min())),
        min(visible[1], int(ys.min())),
        max(visible[2], int(xs.max()) + 1),
        max(visible[3], int(ys.max()) + 1),
    )


def extract_boxes(world: World, camera: Camera, seg: NDArray[np.int32]) -> list[VisibleBox]:
    h, w = seg.shape
    stats = _per_uid(seg, world._floor_max)
    pose = world.camera_pose(camera)
    thr = world.config.occlusion_threshold
    scale = min(1.0, 192.0 / w)  # the occlusion pass only counts pixels: a small render will do

    def make(name: str, kind: str, uids: list[int], frac: float = 1.0, hidden: bool = False) -> VisibleBox:
        x1, y1, x2, y2, n = _union([stats[u] for u in uids if u in stats])
        cut = x1 <= 0 or y1 <= 0 or x2 >= w or y2 >= h
        amodal = None
        if kind == "ugv" and world.config.amodal_boxes:
            amodal = _amodal(world, camera, uids, (x1, y1, x2, y2)) if hidden else (x1, y1, x2, y2)
        return VisibleBox(name, kind, x1, y1, x2, y2, n, frac, cut, frac < thr, amodal)

    out: list[VisibleBox] = []
    for i, (u, p) in enumerate(world.active_ugvs()):
        if u not in stats and p not in stats:
            continue
        frac = 1.0
        occluders = _nearer_overlapping(world, camera, [u, p], pose)
        if occluders:
            visible = sum(stats[k][4] for k in (u, p) if k in stats)
            if world.config.occlusion == "render":
                full = world.isolated_pixels(camera, [u, p], scale)
            else:
                full = visible + _hull_hidden(world, camera, u, occluders, seg, pose)
            frac = min(1.0, visible / full) if full > 0 else 1.0
        out.append(make(f"ugv{i}", "ugv", [u, p], frac, hidden=bool(occluders)))
        if p in stats:
            out.append(make(f"pad{i}", "pad", [p]))
    for uid in world.movable():
        kind = world.kinds[uid]
        if kind in ("obstacle", "plate") and uid in stats:
            out.append(make(world.names[uid], kind, [uid]))
    return out
