"""`uavugv dataset ingest`: a real lab's recording into the generated datasets' layout and columns.

Inputs: frames (an image folder, sorted by name, or a video), their timestamps (a CSV `image,timestamp_s` or
`frame,timestamp_s`; else the video's clock or `--fps`), a VICON-style CSV (services/sim/vicon.py), and YOLO label
files made with an annotation tool (`<image stem>.txt`; for a video `NNNNNN.txt` by frame index). Each frame takes
the UAV's and every UGV's mocap sample nearest in time; a frame whose UAV sample is further than `--tolerance`
is dropped and counted. Boxes are matched to UGV subjects by projecting each UGV's mocap position into the image
(camera from `--fov`, `--pitch`, `--mount-x`; Hungarian assignment on pixel distance); unmatched boxes keep their
YOLO label but get no frames.csv row, and are counted. `--filter` applies the blur/static/duplicate rules.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from services.sim.config import CameraConfig
from services.sim.dataset import BASE_COLUMNS, MOCAP_COLUMNS, assign_splits
from services.sim.filters import FilterConfig, FrameFilter
from services.sim.geometry import bearing_deg, camera_pose, project, quaternion_yaw, relative_heading_deg, wrap_deg
from services.sim.tasks.detection import COLUMNS
from services.sim.vicon import IngestError, Mocap, read_vicon

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def read_timestamps(path: Path) -> dict[str, float]:
    """image name (or frame index as text) -> seconds."""
    out: dict[str, float] = {}
    with path.open(newline="", encoding="utf-8-sig") as fh:
        reader = csv.reader(fh)
        header = [c.strip().lower() for c in next(reader, [])]
        if "timestamp_s" not in header or not ({"image", "frame"} & set(header)):
            raise IngestError(f"{path}:1: header must hold 'image' or 'frame', and 'timestamp_s'; got {header}")
        key = header.index("image") if "image" in header else header.index("frame")
        col = header.index("timestamp_s")
        for line, row in enumerate(reader, start=2):
            if not any(c.strip() for c in row):
                continue
            if len(row) <= max(key, col):
                raise IngestError(f"{path}:{line}: expected {len(header)} columns, got {len(row)}")
            try:
                out[row[key].strip()] = float(row[col])
            except ValueError:
                raise IngestError(f"{path}:{line}: timestamp_s is not a number: {row[col]!r}") from None
    return out


def read_labels(path: Path) -> list[tuple[int, float, float, float, float]] | None:
    if not path.exists():
        return None
    out = []
    for line, text in enumerate(path.read_text().splitlines(), start=1):
        if not text.strip():
            continue
        parts = text.split()
        try:
            cls, cx, cy, w, h = int(parts[0]), *(float(v) for v in parts[1:5])
        except (ValueError, IndexError):
            raise IngestError(f"{path}:{line}: expected 'class cx cy w h', got {text!r}") from None
        if len(parts) != 5 or not all(0.0 <= v <= 1.0 for v in (cx, cy, w, h)):
            raise IngestError(f"{path}:{line}: expected 5 values with cx cy w h in [0, 1], got {text!r}")
        out.append((cls, cx, cy, w, h))
    return out


def frames(source: Path, stamps: dict[str, float] | None, fps: float | None) -> Iterator[tuple[str, float, Any]]:
    """(label stem, time s, image) in time order."""
    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        for i, p in enumerate(files):
            if stamps is not None:
                t = stamps.get(p.name, stamps.get(str(i)))
                if t is None:
                    raise IngestError(f"no timestamp for {p.name} (frame {i}) in the timestamps file")
            elif fps:
                t = i / fps
            else:
                raise IngestError("an image folder needs --timestamps or --fps")
            img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise IngestError(f"{p}: not a readable image")
            yield p.stem, float(t), img
        return
    cap = cv2.VideoCapture(str(source))
    if not cap.isOpened():
        raise IngestError(f"{source}: neither an image folder nor a readable video")
    i = 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        t = stamps.get(str(i)) if stamps is not None else (i / fps if fps else cap.get(cv2.CAP_PROP_POS_MSEC) / 1e3)
        if t is None:
            raise IngestError(f"no timestamp for video frame {i} in the timestamps file")
        yield f"{i:06d}", float(t), cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
        i += 1
    cap.release()


def match(boxes: NDArray[np.float64], expected: NDArray[np.float64], max_px: float) -> list[tuple[int, int]]:
    """Assign boxes (N, 4 xyxy) to expected UGV centres (M, 2) by pixel distance of the box centre."""
    if len(boxes) == 0 or len(expected) == 0:
        return []
    centres = np.stack([(boxes[:, 0] + boxes[:, 2]) / 2, (boxes[:, 1] + boxes[:, 3]) / 2], axis=1)
    cost = np.linalg.norm(centres[:, None, :] - expected[None, :, :], axis=2)
    cost = np.where(np.isnan(cost), 1e9, cost)
    r, c = linear_sum_assignment(cost)
    return [(int(i), int(j)) for i, j in zip(r, c, strict=True) if cost[i, j] <= max_px]


def _pose(mocap: Mocap, name: str, t: float, tol: float) -> tuple[NDArray[np.float64], float] | None:
    track = mocap.tracks.get(name)
    if track is None:
        return None
    i, dt = track.nearest(t)
    if dt > tol:
        return None
    return track.pos[i], quaternion_yaw(tuple(track.quat[i]))  # type: ignore[arg-type]


def _row(
    stem_rel: str,
    split: str,
    w: int,
    h: int,
    box: tuple[float, ...],
    ugv: str,
    uav: tuple[Any, float],
    ugv_pose: tuple[Any, float],
    pitch: float,
    group: int,
    t: float,
) -> dict[str, Any]:
    (upos, uyaw), (gpos, gyaw) = uav, ugv_pose
    x1, y1, x2, y2 = box
    bw, bh = max(x2 - x1, 1e-9), max(y2 - y1, 1e-9)
    cut = x1 <= 0.5 or y1 <= 0.5 or x2 >= w - 0.5 or y2 >= h - 0.5
    uxy, gxy = (float(upos[0]), float(upos[1])), (float(gpos[0]), float(gpos[1]))
    return {
        "frame": int(Path(stem_rel).stem), "split": split, "image": stem_rel, "width": w, "height": h, "ugv": ugv,
        "x1": round(x1, 2), "y1": round(y1, 2), "x2": round(x2, 2), "y2": round(y2, 2),
        "cx": round((x1 + x2) / (2 * w), 6), "cy": round((y1 + y2) / (2 * h), 6),
        "area": round(bw * bh / (w * h), 8), "aspect": round(bh / bw, 6),
        "uav_x": round(uxy[0], 5), "uav_y": round(uxy[1], 5), "uav_yaw_deg": round(wrap_deg(math.degrees(uyaw)), 5),
        "ugv_x": round(gxy[0], 5), "ugv_y": round(gxy[1], 5), "theta_deg": round(bearing_deg(uxy, gxy), 6),
        "rel_heading_deg": round(relative_heading_deg(uxy, uyaw, gxy), 6), "occluded": int(cut), "cut_off": int(cut),
        "visible_frac": "", "pixels": round(bw * bh), "distance_m": round(math.dist(uxy, gxy), 4),
        "ugv_yaw_deg": round(math.degrees(gyaw), 4), "uav_z": round(float(upos[2]), 4), "pitch_deg": pitch,
        "episode": group, "timestamp_s": round(t, 6),
    }  # fmt: skip


def ingest(a: argparse.Namespace) -> dict[str, Any]:
    out = Path(a.out)
    mocap = read_vicon(a.vicon, a.vicon_rate, a.rotation)
    ugvs = [s for s in a.ugv_subjects.split(",") if s]
    for name in [a.uav_subject, *ugvs]:
        if name not in mocap.tracks:
            raise IngestError(f"{a.vicon}: no subject {name!r}; subjects: {', '.join(sorted(mocap.tracks))}")
    stamps = read_timestamps(Path(a.timestamps)) if a.timestamps else None
    filt = FrameFilter(FilterConfig()) if a.filter else None
    counts = {"frames": 0, "kept": 0, "no_mocap": 0, "blurry": 0, "static": 0, "duplicate": 0, "unlabelled": 0,
              "boxes": 0, "unmatched_boxes": 0, "rows": 0}  # fmt: skip
    kept: list[tuple[str, float, Any, tuple[Any, float], dict[str, tuple[Any, float]]]] = []
    for stem, t, grey in frames(Path(a.frames), stamps, a.fps):
        counts["frames"] += 1
        uav = _pose(mocap, a.uav_subject, t, a.tolerance)
        if uav is None:
            counts["no_mocap"] += 1
            continue
        rule = filt.check(grey) if filt else None
        if rule:
            counts[rule] += 1
            continue
        poses = {g: p for g in ugvs if (p := _pose(mocap, g, t, a.tolerance)) is not None}
        kept.append((stem, t, grey, uav, poses))
    groups = [i // a.episode_frames for i in range(len(kept))]
    splits = assign_splits(groups, a.seed)
    cam = CameraConfig(width=1, height=1, fov_deg=a.fov, pitch_deg=a.pitch, mount_xyz=(a.mount_x, 0.0, 0.0))
    rows: list[dict[str, Any]] = []
    mocap_rows: list[list[Any]] = []
    for s in ("train", "val", "test"):
        (out / "images" / s).mkdir(parents=True, exist_ok=True)
        (out / "labels" / s).mkdir(parents=True, exist_ok=True)
    for i, (stem, t, grey, uav, poses) in enumerate(kept):
        split = splits[groups[i]]
        h, w = grey.shape
        rel = f"images/{split}/{i:06d}.png"
        cv2.imwrite(str(out / rel), grey)
        labels = read_labels(Path(a.labels) / f"{stem}.txt")
        if labels is None:
            counts["unlabelled"] += 1
            labels = []
        (out / f"labels/{split}/{i:06d}.txt").write_text("".join(f"{c} {x:.6f} {y:.6f} {bw:.6f} {bh:.6f}\n"
                                                                 for c, x, y, bw, bh in labels))  # fmt: skip
        counts["boxes"] += len(labels)
        cam_i = CameraConfig(width=w, height=h, fov_deg=cam.fov_deg, pitch_deg=cam.pitch_deg, mount_xyz=cam.mount_xyz)
        pose = camera_pose(tuple(uav[0]), uav[1], cam_i)  # type: ignore[arg-type]
        names = list(poses)
        expected = project(np.array([[*poses[g][0][:2], poses[g][0][2] + 0.2] for g in names]).reshape(-1, 3), pose,
                           cam_i)  # fmt: skip
        boxes = np.array([[(x - bw / 2) * w, (y - bh / 2) * h, (x + bw / 2) * w, (y + bh / 2) * h]
                          for _, x, y, bw, bh in labels]).reshape(-1, 4)  # fmt: skip
        pairs = match(boxes, expected, a.match_px * w)
        counts["unmatched_boxes"] += len(labels) - len(pairs)
        for bi, gi in pairs:
            g = names[gi]
            rows.append(_row(rel, split, w, h, tuple(boxes[bi]), f"ugv{ugvs.index(g)}", uav, poses[g], a.pitch,
                             groups[i], t))  # fmt: skip
        for body, (p, yaw) in [("uav", uav), *[(f"ugv{ugvs.index(g)}", poses[g]) for g in names]]:
            q = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
            mocap_rows.append([i, round(t, 6), body, *[round(float(v), 6) for v in p], *[round(v, 7) for v in q]])
    with (out / "frames.csv").open("w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=list(BASE_COLUMNS) + list(COLUMNS))
        wr.writeheader()
        wr.writerows(rows)
    with (out / "mocap.csv").open("w", newline="") as fh:
        wm = csv.writer(fh)
        wm.writerow(MOCAP_COLUMNS)
        wm.writerows(mocap_rows)
    w0, h0 = (kept[0][2].shape[1], kept[0][2].shape[0]) if kept else (0, 0)
    f = (h0 / 2) / math.tan(math.radians(a.fov) / 2) if kept else 0.0
    (out / "dataset.yaml").write_text(
        f"# YOLO dataset written by uavugv dataset ingest\npath: {out.resolve()}\ntrain: images/train\n"
        f"val: images/val\ntest: images/test\nnc: 1\nnames: ['ugv']\ncamera:\n  width: {w0}\n  height: {h0}\n"
        f"  fov_deg: {a.fov}\n  fx: {f:.6f}\n  fy: {f:.6f}\n  cx: {w0 / 2}\n  cy: {h0 / 2}\n"
        f"  mount_x_m: {a.mount_x}\n  pitch_deg: {a.pitch}\n"
    )
    counts["kept"], counts["rows"] = len(kept), len(rows)
    meta = {"source": "ingest", "subjects": {"uav": a.uav_subject, **{f"ugv{i}": g for i, g in enumerate(ugvs)}},
            "tolerance_s": a.tolerance, "counts": counts}  # fmt: skip
    (out / "meta.json").write_text(json.dumps(meta, indent=1) + "\n")
    return counts


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="uavugv dataset ingest", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--frames", required=True, help="image folder or video file")
    p.add_argument("--timestamps", default=None, help="CSV: image (or frame), timestamp_s")
    p.add_argument("--fps", type=float, default=None, help="frame rate when there is no timestamps file")
    p.add_argument("--vicon", required=True, help="VICON-style CSV export")
    p.add_argument("--vicon-rate", type=float, default=100.0, help="mocap rate when the CSV has no Time column")
    p.add_argument("--rotation", choices=["euler_deg", "euler_rad", "quat"], default="euler_deg")
    p.add_argument("--labels", required=True, help="folder of YOLO label files (<image stem>.txt)")
    p.add_argument("--uav-subject", default="UAV")
    p.add_argument("--ugv-subjects", default="Husky", help="comma-separated VICON subject names of the UGVs")
    p.add_argument("--tolerance", type=float, default=0.01, help="max |frame time - mocap time|, s")
    p.add_argument("--fov", type=float, default=60.0, help="camera vertical field of view, degrees")
    p.add_argument("--pitch", type=float, default=20.0, help="camera pitch down, degrees")
    p.add_argument("--mount-x", type=float, default=0.0, help="camera ahead of the UAV's mocap origin, m")
    p.add_argument("--match-px", type=float, default=0.25, help="max box-to-projection distance, share of width")
    p.add_argument("--filter", action="store_true", help="drop blurry, static and duplicate frames")
    p.add_argument("--episode-frames", type=int, default=20, help="consecutive frames kept in one split")
    p.add_argument("--seed", type=int, default=0, help="seed of the 80/10/10 split")
    p.add_argument("--out", required=True)
    return p


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    try:
        counts = ingest(a)
    except (IngestError, FileNotFoundError) as exc:
        print(f"uavugv dataset ingest: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(counts))
    return 0
