"""YOLO-format data (DIR/images/<split>/*.png + DIR/labels/<split>/*.txt, `class cx cy w h` normalised),
letterboxing, and the training augmentations: mosaic, random affine (small rotation, translation, scale),
brightness, horizontal/vertical flips.

Images are decoded once, grayscale, resized so the long side is `imgsz`, and kept in RAM (6000 frames at 320
are ~0.6 GB): on a 2-core machine, decoding PNGs every epoch would cost as much as the training step.
"""

from __future__ import annotations

import math
import random
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

PAD = 114
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp")


@dataclass
class AugmentConfig:
    mosaic: float = 1.0  # probability of a 4-image mosaic
    degrees: float = 3.0  # rotation, +-
    translate: float = 0.1  # fraction of the image, +-
    scale: float = 0.3  # gain in [1 - scale, 1 + scale] (upstream 0.5; our test frames are at native scale)
    brightness: float = 0.4  # value gain in [1 - b, 1 + b]
    fliplr: float = 0.5
    flipud: float = 0.1  # the paper flips vertically too; kept rare since a forward camera sees ground below
    crop: int = 0  # > 0: train on crop x crop windows of the imgsz-scaled frames (cheaper steps, same scale)
    object_centred: float = 0.8  # with crop: probability that the window centres on (near) a random object
    # A box that a crop, a mosaic tile or the affine cuts to under a fifth of its area is dropped, but the sliver
    # stays in the image as background, while the sim labels every UGV with 20 visible pixels however much the
    # frame border cuts it. True: keep every box still over 2 px a side, as the test labels are made.
    keep_slivers: bool = False


def list_split(root: str | Path, split: str) -> list[Path]:
    """Image paths of one split; `all` joins train, val and test; `root` may list several folders, "A,B"."""
    splits = ("train", "val", "test") if split == "all" else (split,)
    out: list[Path] = []
    for r in str(root).split(","):
        for s in splits:
            d = Path(r) / "images" / s
            if d.is_dir():
                out += sorted(p for p in d.iterdir() if p.suffix.lower() in IMAGE_EXTS)
    return out


def label_path(image: Path) -> Path:
    parts = list(image.parts)
    i = len(parts) - 1 - parts[::-1].index("images")
    parts[i] = "labels"
    return Path(*parts).with_suffix(".txt")


def read_labels(image: Path) -> np.ndarray:
    """(n, 5) float32: class, cx, cy, w, h normalised; empty when there is no label file."""
    p = label_path(image)
    if not p.exists():
        return np.zeros((0, 5), np.float32)
    rows = [line.split() for line in p.read_text().splitlines() if line.strip()]
    return np.array(rows, np.float32).reshape(-1, 5)


def read_gray(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise FileNotFoundError(f"cannot read image {path}")
    return img


def letterbox(img: np.ndarray, size: int) -> tuple[np.ndarray, float, tuple[int, int]]:
    """Resize keeping aspect so the long side is `size`, pad to size x size. Returns image, gain, (padx, pady)."""
    h, w = img.shape[:2]
    r = size / max(h, w)
    nw, nh = round(w * r), round(h * r)
    if (nw, nh) != (w, h):
        img = cv2.resize(img, (nw, nh), interpolation=cv2.INTER_AREA if r < 1 else cv2.INTER_LINEAR)
    px, py = (size - nw) // 2, (size - nh) // 2
    if (nw, nh) != (size, size):
        img = cv2.copyMakeBorder(img, py, size - nh - py, px, size - nw - px, cv2.BORDER_CONSTANT, value=PAD)
    return img, r, (px, py)


def xywhn_to_xyxy(lab: np.ndarray, w: float, h: float, px: float = 0, py: float = 0) -> np.ndarray:
    out = np.empty((len(lab), 4), np.float32)
    out[:, 0] = w * (lab[:, 0] - lab[:, 2] / 2) + px
    out[:, 1] = h * (lab[:, 1] - lab[:, 3] / 2) + py
    out[:, 2] = w * (lab[:, 0] + lab[:, 2] / 2) + px
    out[:, 3] = h * (lab[:, 1] + lab[:, 3] / 2) + py
    return out


def random_affine(
    img: np.ndarray,
    boxes: np.ndarray,
    size: int,
    aug: AugmentConfig,
    rng: random.Random,
    centre: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotate/scale about `centre` (default: the image centre), which lands near the middle of the size x size
    output; translate; crop. boxes (n, 4) xyxy px. Returns image, new boxes and the mask of boxes kept."""
    h, w = img.shape[:2]
    c = np.eye(3)
    c[0, 2], c[1, 2] = centre if centre is not None else (w / 2, h / 2)
    c[:2, 2] *= -1
    r = np.eye(3)
    r[:2] = cv2.getRotationMatrix2D(
        (0, 0), rng.uniform(-aug.degrees, aug.degrees), rng.uniform(1 - aug.scale, 1 + aug.scale)
    )
    t = np.eye(3)
    t[0, 2] = rng.uniform(0.5 - aug.translate, 0.5 + aug.translate) * size
    t[1, 2] = rng.uniform(0.5 - aug.translate, 0.5 + aug.translate) * size
    m = t @ r @ c
    out = cv2.warpAffine(img, m[:2], (size, size), borderValue=PAD)
    if not len(boxes):
        return out, boxes, np.zeros(0, bool)
    corners = boxes[:, [0, 1, 2, 1, 2, 3, 0, 3]].reshape(-1, 2)  # 4 corners per box
    corners = np.c_[corners, np.ones(len(corners))] @ m[:2].T
    corners = corners.reshape(-1, 8)
    xs, ys = corners[:, 0::2], corners[:, 1::2]
    new = np.stack((xs.min(1), ys.min(1), xs.max(1), ys.max(1)), 1)
    new[:, [0, 2]] = new[:, [0, 2]].clip(0, size)
    new[:, [1, 3]] = new[:, [1, 3]].clip(0, size)
    gain = m[0, 0] ** 2 + m[0, 1] ** 2
    keep = _box_candidates(boxes, new, math.sqrt(gain), min_area=0.0 if aug.keep_slivers else 0.2)
    return out, new[keep].astype(np.float32), keep


def _box_candidates(b1: np.ndarray, b2: np.ndarray, s: float, min_px: float = 2, min_area: float = 0.2) -> np.ndarray:
    """Keep boxes still big enough and not mostly cut off by the crop."""
    w1, h1 = (b1[:, 2] - b1[:, 0]) * s, (b1[:, 3] - b1[:, 1]) * s
    w2, h2 = b2[:, 2] - b2[:, 0], b2[:, 3] - b2[:, 1]
    return (w2 > min_px) & (h2 > min_px) & (w2 * h2 / (w1 * h1 + 1e-9) > min_area)


class YoloDataset(Dataset[tuple[torch.Tensor, torch.Tensor]]):
    """Yields (image uint8 (1, S, S), labels (n, 6) = 0, class, cx, cy, w, h normalised)."""

    def __init__(
        self,
        root: str | Path,
        split: str,
        imgsz: int,
        augment: bool = False,
        aug: AugmentConfig | None = None,
        limit: int | None = None,
        seed: int = 0,
        min_age_s: float = 0.0,
    ) -> None:
        self.root, self.split, self.limit = Path(root), split, limit
        self.imgsz, self.augment = imgsz, augment
        self.aug = aug or AugmentConfig()
        self.paths: list[Path] = []
        self.labels: list[np.ndarray] = []
        self.images: list[np.ndarray] = []
        self.refresh(min_age_s=min_age_s)
        if not self.paths:
            raise FileNotFoundError(f"no images under {root}/images/{split}")
        self.seed, self.epoch = seed, 0
        self.mosaic_on = True
        self.rng = random.Random(seed)

    def refresh(self, min_age_s: float = 10.0) -> int:
        """Take in frames added since the last call (a dataset still being generated). A frame is taken once
        its label file exists and both files are older than `min_age_s`, so half-written files are left for
        later. Returns how many were added."""
        known = set(self.paths)
        now = time.time()
        new = []
        for p in list_split(self.root, self.split):
            if p in known:
                continue
            lp = label_path(p)
            if min_age_s > 0 and (not lp.exists() or now - max(p.stat().st_mtime, lp.stat().st_mtime) < min_age_s):
                continue
            new.append(p)
        if self.limit:
            new = new[: max(self.limit - len(self.paths), 0)]
        with ThreadPoolExecutor(4) as ex:
            imgs = list(ex.map(self._load, new))
        for p, img in zip(new, imgs, strict=True):
            if img is not None:
                self.paths.append(p)
                self.labels.append(read_labels(p))
                self.images.append(img)
        return sum(img is not None for img in imgs)

    def _load(self, p: Path) -> np.ndarray | None:
        img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        if img is None:
            return None
        r = self.imgsz / max(img.shape[:2])
        if r != 1:
            img = cv2.resize(
                img,
                (round(img.shape[1] * r), round(img.shape[0] * r)),
                interpolation=cv2.INTER_AREA if r < 1 else cv2.INTER_LINEAR,
            )
        return img

    @property
    def out_size(self) -> int:
        return self.aug.crop or self.imgsz

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        if self.augment:
            # One generator per (seed, epoch, item): the same augmentations whatever the worker count.
            self.rng = random.Random((self.seed * 1_000_003 + self.epoch) * 10_000_019 + i)
            img, cls, boxes = self._augmented(i)
        else:
            img, _, pad = letterbox(self.images[i], self.imgsz)
            h, w = self.images[i].shape[:2]
            cls, boxes = self.labels[i][:, 0], xywhn_to_xyxy(self.labels[i][:, 1:], w, h, *pad)
        s = self.out_size if self.augment else self.imgsz
        lab = np.zeros((len(boxes), 6), np.float32)
        if len(boxes):
            lab[:, 1] = cls
            lab[:, 2] = (boxes[:, 0] + boxes[:, 2]) / 2 / s
            lab[:, 3] = (boxes[:, 1] + boxes[:, 3]) / 2 / s
            lab[:, 4] = (boxes[:, 2] - boxes[:, 0]) / s
            lab[:, 5] = (boxes[:, 3] - boxes[:, 1]) / s
        return torch.from_numpy(np.ascontiguousarray(img))[None], torch.from_numpy(lab)

    def _augmented(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        rng, aug, s = self.rng, self.aug, self.imgsz
        if self.mosaic_on and rng.random() < aug.mosaic:
            canvas, cls, boxes = self._mosaic(i)
        else:
            canvas, _, pad = letterbox(self.images[i], s)
            h, w = self.images[i].shape[:2]
            cls, boxes = self.labels[i][:, 0], xywhn_to_xyxy(self.labels[i][:, 1:], w, h, *pad)
        out, centre = self.out_size, None
        if aug.crop and len(boxes) and rng.random() < aug.object_centred:
            b = boxes[rng.randrange(len(boxes))]
            centre = (
                (b[0] + b[2]) / 2 + rng.uniform(-out / 3, out / 3),
                (b[1] + b[3]) / 2 + rng.uniform(-out / 3, out / 3),
            )
        elif aug.crop:
            centre = (rng.uniform(0, canvas.shape[1]), rng.uniform(0, canvas.shape[0]))
        img, boxes, keep = random_affine(canvas, boxes, out, aug, rng, centre)
        s = out
        cls = cls[keep] if len(keep) else cls[:0]
        gain = rng.uniform(1 - aug.brightness, 1 + aug.brightness)
        lut = np.clip(np.arange(256) * gain, 0, 255).astype(np.uint8)
        img = cv2.LUT(img, lut)
        if rng.random() < aug.fliplr:
            img = img[:, ::-1]
            boxes = boxes.copy()
            boxes[:, [0, 2]] = s - boxes[:, [2, 0]]
        if rng.random() < aug.flipud:
            img = img[::-1]
            boxes = boxes.copy()
            boxes[:, [1, 3]] = s - boxes[:, [3, 1]]
        return img, cls, boxes

    def _mosaic(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Four images around a random centre on a 2S canvas; random_affine then crops it back to S."""
        s, rng = self.imgsz, self.rng
        xc, yc = (int(rng.uniform(s * 0.5, s * 1.5)) for _ in range(2))
        idx = [i] + [rng.randrange(len(self)) for _ in range(3)]
        canvas = np.full((2 * s, 2 * s), PAD, np.uint8)
        all_cls, all_boxes = [], []
        for k, j in enumerate(idx):
            img = self.images[j]
            h, w = img.shape[:2]
            if k == 0:  # top left
                x1a, y1a, x2a, y2a = max(xc - w, 0), max(yc - h, 0), xc, yc
                x1b, y1b, x2b, y2b = w - (x2a - x1a), h - (y2a - y1a), w, h
            elif k == 1:  # top right
                x1a, y1a, x2a, y2a = xc, max(yc - h, 0), min(xc + w, 2 * s), yc
                x1b, y1b, x2b, y2b = 0, h - (y2a - y1a), min(w, x2a - x1a), h
            elif k == 2:  # bottom left
                x1a, y1a, x2a, y2a = max(xc - w, 0), yc, xc, min(2 * s, yc + h)
                x1b, y1b, x2b, y2b = w - (x2a - x1a), 0, w, min(y2a - y1a, h)
            else:  # bottom right
                x1a, y1a, x2a, y2a = xc, yc, min(xc + w, 2 * s), min(2 * s, yc + h)
                x1b, y1b, x2b, y2b = 0, 0, min(w, x2a - x1a), min(y2a - y1a, h)
            canvas[y1a:y2a, x1a:x2a] = img[y1b:y2b, x1b:x2b]
            lab = self.labels[j]
            b = xywhn_to_xyxy(lab[:, 1:], w, h, x1a - x1b, y1a - y1b)
            all_cls.append(lab[:, 0])
            all_boxes.append(b)
        boxes = np.concatenate(all_boxes)
        orig = boxes.copy()
        boxes = boxes.clip(0, 2 * s)
        # Drop boxes that the tile borders cut to slivers, so a half-hidden UGV is not a target.
        keep = _box_candidates(orig, boxes, 1.0, min_area=0.0 if self.aug.keep_slivers else 0.25)
        return canvas, np.concatenate(all_cls)[keep], boxes[keep]


def collate(batch: list[tuple[torch.Tensor, torch.Tensor]]) -> tuple[torch.Tensor, torch.Tensor]:
    imgs, labs = zip(*batch, strict=True)
    for k, lab in enumerate(labs):
        lab[:, 0] = k
    return torch.stack(imgs), torch.cat(labs)
