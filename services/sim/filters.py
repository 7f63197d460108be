"""The paper's frame filtering: drop blurry, static and duplicate frames, and say how many each rule dropped.

- blurry: variance of the Laplacian below `blur_min` (a sharp 640x640 lab frame scores in the hundreds);
- static: mean absolute difference to the previous kept frame below `static_max` grey levels (nothing moved);
- duplicate: a 256-bit difference hash within `dup_bits` bits of any kept frame's (the same view seen again).
Rules apply in that order, to frames in time order; a frame is counted under the first rule that drops it.
`uavugv dataset filter DIR --out DIR2` writes the kept frames as a new dataset (same layout and columns).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class FilterConfig:
    blur_min: float = 30.0
    static_max: float = 0.5
    dup_bits: int = 0
    enabled: tuple[str, ...] = ("blurry", "static", "duplicate")


@dataclass
class FilterReport:
    kept: list[int] = field(default_factory=list)
    dropped: dict[str, list[int]] = field(default_factory=lambda: {"blurry": [], "static": [], "duplicate": []})

    def counts(self) -> dict[str, int]:
        return {"kept": len(self.kept), **{k: len(v) for k, v in self.dropped.items()}}


def sharpness(grey: NDArray[np.uint8]) -> float:
    return float(cv2.Laplacian(grey, cv2.CV_64F).var())


def dhash(grey: NDArray[np.uint8]) -> int:
    """256-bit difference hash: coarse enough to ignore re-encoding noise, fine enough that a UGV that moved a
    little changes it (a 64-bit hash calls most neighbouring video frames duplicates)."""
    small = cv2.resize(grey, (17, 16), interpolation=cv2.INTER_AREA).astype(np.int16)
    bits = (small[:, 1:] > small[:, :-1]).flatten()
    return int(sum(1 << i for i, b in enumerate(bits) if b))


class FrameFilter:
    """Streaming form: `check(grey)` returns the rule that drops the frame, or None (and remembers it as kept)."""

    def __init__(self, cfg: FilterConfig | None = None) -> None:
        self.cfg = cfg or FilterConfig()
        self._prev: NDArray[np.float32] | None = None
        self._hashes: set[int] = set()

    def check(self, grey: NDArray[np.uint8]) -> str | None:
        cfg = self.cfg
        if "blurry" in cfg.enabled and sharpness(grey) < cfg.blur_min:
            return "blurry"
        small = cv2.resize(grey, (160, 160), interpolation=cv2.INTER_AREA).astype(np.float32)
        if (
            "static" in cfg.enabled
            and self._prev is not None
            and float(np.abs(small - self._prev).mean()) < cfg.static_max
        ):
            return "static"
        h = dhash(grey)
        if "duplicate" in cfg.enabled and (
            h in self._hashes or (cfg.dup_bits > 0 and any(bin(h ^ k).count("1") <= cfg.dup_bits for k in self._hashes))
        ):
            return "duplicate"
        self._hashes.add(h)
        self._prev = small
        return None


def filter_frames(frames: Iterable[tuple[int, NDArray[np.uint8]]], cfg: FilterConfig | None = None) -> FilterReport:
    """`frames`: (id, grayscale image) in time order."""
    f = FrameFilter(cfg)
    report = FilterReport()
    for fid, grey in frames:
        rule = f.check(grey)
        if rule is None:
            report.kept.append(fid)
        else:
            report.dropped[rule].append(fid)
    return report


def _images(data: Path) -> list[tuple[int, str]]:
    out = []
    for p in data.glob("images/*/*.png"):
        out.append((int(p.stem), str(p.relative_to(data))))
    return sorted(out)


def _subset_csv(src: Path, dst: Path, keep: set[int]) -> None:
    if not src.exists():
        return
    with src.open(newline="") as fi, dst.open("w", newline="") as fo:
        reader = csv.reader(fi)
        w = csv.writer(fo)
        header = next(reader)
        w.writerow(header)
        col = header.index("frame")
        w.writerows(r for r in reader if int(float(r[col])) in keep)


def write_subset(data: Path, out: Path, keep: set[int]) -> None:
    for fid, rel in _images(data):
        if fid not in keep:
            continue
        for src in (data / rel, data / rel.replace("images/", "labels/", 1).replace(".png", ".txt")):
            if src.exists():
                dst = out / src.relative_to(data)
                dst.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(src, dst)
    for name in ("frames.csv", "mocap.csv"):
        _subset_csv(data / name, out / name, keep)
    for s in ("train", "val", "test"):
        (out / "images" / s).mkdir(parents=True, exist_ok=True)
        (out / "labels" / s).mkdir(parents=True, exist_ok=True)
    if (data / "dataset.yaml").exists():
        text = (data / "dataset.yaml").read_text()
        lines = [f"path: {out.resolve()}" if ln.startswith("path:") else ln for ln in text.splitlines()]
        (out / "dataset.yaml").write_text("\n".join(lines) + "\n")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv dataset filter", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("data", help="dataset folder (images/*/NNNNNN.png)")
    p.add_argument("--out", default=None, help="write the kept frames here as a new dataset")
    p.add_argument("--blur-min", type=float, default=FilterConfig.blur_min)
    p.add_argument("--static-max", type=float, default=FilterConfig.static_max)
    p.add_argument("--dup-bits", type=int, default=FilterConfig.dup_bits)
    a = p.parse_args(argv)
    data = Path(a.data)
    images = _images(data)
    if not images:
        print(f"uavugv dataset filter: no images under {data}/images/*/", file=sys.stderr)
        return 2
    cfg = FilterConfig(a.blur_min, a.static_max, a.dup_bits)
    report = filter_frames(((fid, cv2.imread(str(data / rel), cv2.IMREAD_GRAYSCALE)) for fid, rel in images), cfg)
    if a.out:
        write_subset(data, Path(a.out), set(report.kept))
    print(json.dumps({"frames": len(images), **report.counts()}))
    return 0
