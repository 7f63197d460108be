"""A fast box-only fixture: Husky-sized boxes projected through a pitched pinhole camera, written as frames.csv.

No images are rendered: this stands in for `uavugv dataset generate` in tests and in quick experiments, with the
same columns, so everything downstream runs on either. Boxes are the projected 3-D box of the UGV body
(1.0 x 0.67 x 0.4 m) rounded outward to whole pixels, the way a mask-derived box is.

    python -m services.heading.synth --out runs/synth --frames 4000 --seed 0
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from services.heading.baseline import Camera

HUSKY_LWH_M = (1.01, 0.692, 0.405)  # services/sim/bodies.py: bumpers, wheels, top plate
COLUMNS = [
    "frame",
    "split",
    "image",
    "width",
    "height",
    "ugv",
    "x1",
    "y1",
    "x2",
    "y2",
    "cx",
    "cy",
    "area",
    "aspect",
    "uav_x",
    "uav_y",
    "uav_yaw_deg",
    "ugv_x",
    "ugv_y",
    "theta_deg",
    "rel_heading_deg",
    "occluded",
    "ugv_yaw_deg",
]


def ugv_corners(x: float, y: float, yaw_rad: float, lwh: tuple[float, float, float] = HUSKY_LWH_M) -> np.ndarray:
    """The 8 corners (8, 3) of a UGV body box standing on the ground at (x, y) with yaw, in the same frame."""
    length, width, height = lwh
    sx = np.array([1, 1, -1, -1, 1, 1, -1, -1]) * length / 2
    sy = np.array([1, -1, 1, -1, 1, -1, 1, -1]) * width / 2
    sz = np.array([0, 0, 0, 0, 1, 1, 1, 1]) * height
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.stack([x + c * sx - s * sy, y + s * sx + c * sy, sz], axis=1)


def box_of(camera: Camera, corners_body: np.ndarray) -> tuple[float, float, float, float] | None:
    """Pixel box of the corners, rounded outward and clipped to the image; None when not in view."""
    if not camera.in_front(corners_body).all():
        return None
    uv = camera.project(corners_body)
    x1, y1 = math.floor(uv[:, 0].min()), math.floor(uv[:, 1].min())
    x2, y2 = math.ceil(uv[:, 0].max()), math.ceil(uv[:, 1].max())
    x1, y1, x2, y2 = max(x1, 0), max(y1, 0), min(x2, camera.width - 1), min(y2, camera.height - 1)
    if x2 - x1 < 2 or y2 - y1 < 2:
        return None
    return float(x1), float(y1), float(x2), float(y2)


def generate(
    n_frames: int,
    seed: int = 0,
    camera: Camera | None = None,
    range_m: tuple[float, float] = (1.5, 8.0),
    half_fov_deg: float = 32.0,
    move_uav: bool = False,
) -> list[dict[str, object]]:
    """Rows of one UGV per frame at a random range, bearing and orientation; the split is 80/10/10 at random."""
    camera = camera or Camera.from_fov(640, 640)
    rng = np.random.default_rng(seed)
    rows: list[dict[str, object]] = []
    frame = 0
    while len(rows) < n_frames:
        rng_m = rng.uniform(*range_m)
        bearing = math.radians(rng.uniform(-half_fov_deg, half_fov_deg))
        theta = rng.uniform(-math.pi, math.pi)
        uav_x, uav_y, uav_yaw = (
            (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi)) if move_uav else (0.0, 0.0, 0.0)
        )
        bx, by = rng_m * math.cos(bearing), rng_m * math.sin(bearing)  # UGV in the UAV body frame
        box = box_of(camera, ugv_corners(bx, by, theta - uav_yaw))
        if box is None:
            continue
        c, s = math.cos(uav_yaw), math.sin(uav_yaw)
        ugv_x, ugv_y = uav_x + c * bx - s * by, uav_y + s * bx + c * by
        x1, y1, x2, y2 = box
        split = ("train", "val", "test")[int(rng.choice(3, p=[0.8, 0.1, 0.1]))]
        rows.append(
            {
                "frame": frame,
                "split": split,
                "image": f"images/{split}/{frame:06d}.png",
                "width": camera.width,
                "height": camera.height,
                "ugv": "husky0",
                "x1": x1,
                "y1": y1,
                "x2": x2,
                "y2": y2,
                "cx": (x1 + x2) / 2,
                "cy": (y1 + y2) / 2,
                "area": (x2 - x1) * (y2 - y1),
                "aspect": (y2 - y1) / (x2 - x1),
                "uav_x": uav_x,
                "uav_y": uav_y,
                "uav_yaw_deg": math.degrees(uav_yaw),
                "ugv_x": ugv_x,
                "ugv_y": ugv_y,
                "theta_deg": math.degrees(math.atan2(ugv_y - uav_y, ugv_x - uav_x)),
                "ugv_yaw_deg": math.degrees(theta),
                "rel_heading_deg": math.degrees(math.atan2(by, bx)),
                "occluded": 0,
            }
        )
        frame += 1
    return rows


# Face shades (front, back, left, right, top) so that a crop shows which way the box faces.
FACES = (((0, 1, 5, 4), 70), ((2, 3, 7, 6), 110), ((0, 2, 6, 4), 150), ((1, 3, 7, 5), 175), ((4, 5, 7, 6), 215))


def render(camera: Camera, corners: np.ndarray, seed: int) -> np.ndarray:
    """A grey image of the box: visible faces filled far to near (painter's order), a noisy floor around it."""
    import cv2

    rng = np.random.default_rng(seed)
    img = np.clip(rng.normal(95, 6, (camera.height, camera.width)), 0, 255).astype(np.uint8)
    uv = camera.project(corners)
    cam_pos = np.array([camera.mount_x_m, 0.0, camera.height_m])
    depth = [float(np.linalg.norm(corners[list(idx)].mean(axis=0) - cam_pos)) for idx, _ in FACES]
    for k in np.argsort(depth)[::-1]:
        idx, shade = FACES[k]
        cv2.fillConvexPoly(img, np.round(uv[list(idx)] * 16).astype(np.int32), int(shade), cv2.LINE_AA, shift=4)
    return img


def write(out: str | Path, rows: list[dict[str, object]], camera: Camera, fov_deg: float, images: bool = False) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if images:
        import cv2

        for r in rows:
            path = out / str(r["image"])
            path.parent.mkdir(parents=True, exist_ok=True)
            bx, by = _body_xy(r)
            corners = ugv_corners(bx, by, math.radians(float(r["ugv_yaw_deg"]) - float(r["uav_yaw_deg"])))
            cv2.imwrite(str(path), render(camera, corners, int(r["frame"])))  # type: ignore[call-overload]
    with (out / "frames.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    (out / "dataset.yaml").write_text(
        f"# synthetic box-only fixture (services/heading/synth.py)\ncamera:\n  width: {camera.width}\n"
        f"  height: {camera.height}\n  fov_deg: {fov_deg}\n  pitch_deg: {camera.pitch_deg}\n"
        f"  height_m: {camera.height_m}\n  mount_x_m: {camera.mount_x_m}\n"
    )
    return out


def _body_xy(r: dict[str, object]) -> tuple[float, float]:
    dx, dy = float(r["ugv_x"]) - float(r["uav_x"]), float(r["ugv_y"]) - float(r["uav_y"])  # type: ignore[arg-type]
    yaw = math.radians(float(r["uav_yaw_deg"]))  # type: ignore[arg-type]
    return math.cos(yaw) * dx + math.sin(yaw) * dy, -math.sin(yaw) * dx + math.cos(yaw) * dy


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m services.heading.synth",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True)
    p.add_argument("--frames", type=int, default=4000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--size", type=int, default=640)
    p.add_argument("--fov-deg", type=float, default=60.0)
    p.add_argument("--pitch-deg", type=float, default=20.0)
    p.add_argument("--height-m", type=float, default=1.5)
    p.add_argument("--move-uav", action="store_true", help="random UAV pose too (heading stays relative)")
    p.add_argument("--images", action="store_true", help="also draw shaded images (for the crop model)")
    a = p.parse_args(argv)
    cam = Camera.from_fov(a.size, a.size, a.fov_deg, a.pitch_deg, a.height_m)
    out = write(a.out, generate(a.frames, a.seed, cam, move_uav=a.move_uav), cam, a.fov_deg, a.images)
    print(f"wrote {a.frames} rows to {out / 'frames.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
