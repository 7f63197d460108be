"""`uavugv dataset show DIR`: a contact-sheet PNG of random frames with their boxes and labels drawn.

Boxes come from frames.csv (green; red when flagged occluded / cut off, with the relative heading), or from the
YOLO label files when a frame has no rows; tasks without boxes (collision, landing) get their label columns
written on the tile.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

BASE = ("frame", "split", "image", "width", "height")


def _rows(data: Path) -> dict[str, list[dict[str, str]]]:
    by_image: dict[str, list[dict[str, str]]] = {}
    path = data / "frames.csv"
    if path.exists():
        with path.open(newline="") as fh:
            for r in csv.DictReader(fh):
                by_image.setdefault(r["image"], []).append(r)
    return by_image


def _yolo(data: Path, rel: str, w: int, h: int) -> list[tuple[int, int, int, int]]:
    label = data / rel.replace("images/", "labels/", 1).rsplit(".", 1)[0]
    label = label.with_suffix(".txt")
    if not label.exists():
        return []
    out = []
    for line in label.read_text().splitlines():
        _, cx, cy, bw, bh = (float(v) for v in line.split()[:5])
        out.append((int((cx - bw / 2) * w), int((cy - bh / 2) * h), int((cx + bw / 2) * w), int((cy + bh / 2) * h)))
    return out


def tile(data: Path, rel: str, rows: list[dict[str, str]], size: int) -> NDArray[np.uint8]:
    grey = cv2.imread(str(data / rel), cv2.IMREAD_GRAYSCALE)
    if grey is None:
        raise FileNotFoundError(f"cannot read image {data / rel}")
    img = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    h, w = grey.shape
    s = size / max(h, w)
    img = cv2.resize(img, (round(w * s), round(h * s)), interpolation=cv2.INTER_AREA)
    boxed = [r for r in rows if r.get("x1", "") != ""]
    for r in boxed:
        x1, y1, x2, y2 = (int(float(r[k]) * s) for k in ("x1", "y1", "x2", "y2"))
        flagged = r.get("occluded", "0") == "1"
        colour = (0, 0, 255) if flagged else (0, 220, 0)
        cv2.rectangle(img, (x1, y1), (max(x1, x2 - 1), max(y1, y2 - 1)), colour, 1)
        text = f"{r.get('ugv', '')} {float(r['rel_heading_deg']):+.1f}" if "rel_heading_deg" in r else r.get("ugv", "")
        cv2.putText(img, text, (x1, max(10, y1 - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.35, colour, 1, cv2.LINE_AA)
    if not boxed:
        for x1, y1, x2, y2 in _yolo(data, rel, w, h):
            cv2.rectangle(img, (int(x1 * s), int(y1 * s)), (int(x2 * s), int(y2 * s)), (0, 220, 0), 1)
        if rows:  # a task without boxes: print its label columns
            extra = [f"{k}={v}" for k, v in rows[0].items() if k not in BASE][:6]
            for j, text in enumerate(extra):
                cv2.putText(img, text[:40], (4, 14 + 13 * j), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 200, 255), 1)
    cv2.putText(img, Path(rel).name, (4, img.shape[0] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 200, 0), 1)
    return img


def contact_sheet(data: Path, n: int = 12, cols: int = 4, size: int = 320, seed: int = 0) -> NDArray[np.uint8]:
    images = sorted(str(p.relative_to(data)) for p in data.glob("images/*/*.png"))
    if not images:
        raise FileNotFoundError(f"no images under {data}/images/*/")
    rows = _rows(data)
    pick = np.random.default_rng(seed).choice(len(images), size=min(n, len(images)), replace=False)
    tiles = [tile(data, images[i], rows.get(images[i], []), size) for i in sorted(pick)]
    th, tw = max(t.shape[0] for t in tiles), max(t.shape[1] for t in tiles)
    grid = np.zeros((th * -(-len(tiles) // cols), tw * min(cols, len(tiles)), 3), np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        grid[r * th : r * th + t.shape[0], c * tw : c * tw + t.shape[1]] = t
    return grid


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv dataset show", description=__doc__)
    p.add_argument("data", help="dataset folder")
    p.add_argument("--out", default=None, help="PNG path (default: DIR/contact_sheet.png)")
    p.add_argument("--n", type=int, default=12, help="frames on the sheet")
    p.add_argument("--cols", type=int, default=4)
    p.add_argument("--size", type=int, default=320, help="tile size, pixels")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    data = Path(a.data)
    try:
        sheet = contact_sheet(data, a.n, a.cols, a.size, a.seed)
    except FileNotFoundError as exc:
        print(f"uavugv dataset show: {exc}", file=sys.stderr)
        return 2
    out = Path(a.out) if a.out else data / "contact_sheet.png"
    cv2.imwrite(str(out), sheet)
    print(out)
    return 0
