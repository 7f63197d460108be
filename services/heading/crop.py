"""A small network that also looks at the crop: what the box alone cannot say (the UGV's orientation).

A box hides which way the UGV faces, and at close range that moves the UGV's reference point inside its box by
degrees of bearing. A 48x48 grayscale crop around the box shows it. `CropNet`: three strided 3x3 convolutions
and a global average pool give 64 numbers, joined with the standardised box features and fed to an MLP that
predicts the standardised heading. Training mirrors each sample left-right half the time (image flipped,
box mirrored, heading negated): exact for a camera with no roll mounted on the UAV's axis.

Trained and evaluated offline on datasets with images (`--data` takes several folders, comma-separated); the
heading service and the closed loop use the shipped one by default, with the C1 frame each detection came from.
"""

from __future__ import annotations

import hashlib
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from services.common.cli import positive_int
from services.common.files import write_whole
from services.heading.baseline import Camera
from services.heading.dataset import Rows, image_groups
from services.heading.features import FEATURE_SETS, Normaliser, box_features
from services.heading.model import ModelConfig

log = logging.getLogger("heading.crop")
SIZE = 48
PAD = 0.15  # context around the box, as a share of its size
HARD_VISIBLE = 0.8  # see hard_rows
CACHE = Path("runs/heading_crop_cache")  # crops are keyed by dataset path and boxes
REFINER_FILE = "heading_refiner.pt"  # a crop model's box refiner, beside its checkpoint (save_crop)
EDGES = ("clip", "fill")  # see crop_box


@dataclass
class ImageSize:
    """Per-box image width and height: what the crop model needs from a dataset's rows (Rows has both)."""

    width: np.ndarray
    height: np.ndarray


def crop_box(img: np.ndarray, box: np.ndarray, size: int = SIZE, edge: str = "clip", pad: float = PAD) -> np.ndarray:
    """One box's (size, size) uint8 crop, expanded by `pad` of its size on each side; zeros when degenerate. `edge`: what a crop that runs
    past the image border holds there. "clip" (models up to v5) cuts the window at the border, so a box at the
    edge is stretched across the whole crop and the crop no longer says where the box ends; "fill" keeps the
    window and fills what lies outside the image with black, so the box sits where it always does and the
    border shows (the largest errors on two default-range sets were UGVs cut by the image's left edge)."""
    import cv2

    if edge not in EDGES:
        raise ValueError(f"edge={edge!r}: want one of {EDGES}")
    x1, y1, x2, y2 = (float(v) for v in box)
    pw, ph = pad * (x2 - x1) + 2, pad * (y2 - y1) + 2
    a, b = int(math.floor(x1 - pw)), int(math.floor(y1 - ph))
    c, d = int(math.ceil(x2 + pw)), int(math.ceil(y2 + ph))
    h, w = img.shape[:2]
    ca, cb, cc, cd = max(a, 0), max(b, 0), min(c, w), min(d, h)
    if cc - ca < 2 or cd - cb < 2:
        return np.zeros((size, size), np.uint8)
    if edge == "clip":
        window = img[cb:cd, ca:cc]
    else:
        window = np.zeros((d - b, c - a), np.uint8)
        window[cb - b : cd - b, ca - a : cc - a] = img[cb:cd, ca:cc]
    return np.asarray(cv2.resize(window, (size, size), interpolation=cv2.INTER_AREA), np.uint8)


def crops_for(
    rows: Rows,
    data_dir: str | Path,
    xyxy: np.ndarray,
    size: int = SIZE,
    cache_dir: Path | None = CACHE,
    edge: str = "clip",
    pad: float = PAD,
) -> np.ndarray:
    """(N, size, size) uint8 crops of each row's box (expanded by `pad`), resized; cached under runs/."""
    import cv2

    digest = hashlib.sha1(np.ascontiguousarray(xyxy, np.float64).tobytes() + "|".join(rows.image).encode())
    mode = "" if edge == "clip" else f"|{edge}"  # clip: the key of caches made before `edge` existed
    key = hashlib.sha1(f"{Path(data_dir).resolve()}|{size}|{pad}{mode}|{digest.hexdigest()}".encode()).hexdigest()[:16]
    cache = (cache_dir or Path()) / f"{key}.npy"
    if cache_dir is not None and cache.exists():
        return np.load(cache)
    out = np.zeros((len(rows), size, size), np.uint8)
    order = np.argsort(rows.image, kind="stable")
    current, img = None, None
    for i in order:
        if rows.image[i] != current:
            current = rows.image[i]
            img = cv2.imread(str(Path(data_dir) / current), cv2.IMREAD_GRAYSCALE)
            if img is None:
                raise FileNotFoundError(f"cannot read {current} under {data_dir}")
        assert img is not None
        out[i] = crop_box(img, xyxy[i], size, edge, pad)
    if cache_dir is not None:
        cache_dir.mkdir(parents=True, exist_ok=True)
        write_whole(cache, lambda tmp: np.save(tmp, out))  # two trainings may share the cache
    return out


def jitter(
    xyxy: np.ndarray, width: np.ndarray, height: np.ndarray, rng: np.random.Generator, shrink: float = 0.0
) -> np.ndarray:
    """Truth boxes moved the way a detector's are: each edge by a few percent of the box (measured: edge error
    std 0.02-0.05 of the box), and one box in five widened on one side by up to 80 % (a box that takes in the
    roof rails, or a neighbour: merged boxes measured 0.5-0.7 wider). Trained on with the true heading, they
    teach the network to find the UGV inside the crop instead of trusting the box. `shrink`: the share of boxes
    also cut short on one side by up to 40 % (a detector's box that stops at the pillar hiding part of the UGV,
    the largest errors on the pairs tuning set); taught with the true heading and a crop wide enough (`pad`)
    to show the part beyond."""
    w, h = xyxy[:, 2] - xyxy[:, 0], xyxy[:, 3] - xyxy[:, 1]
    out = xyxy + rng.normal(0.0, 0.04, xyxy.shape) * np.stack([w, h, w, h], axis=1)
    wide = rng.random(len(xyxy)) < 0.2
    grow = rng.uniform(0.0, 0.8, len(xyxy)) * w * wide
    left = rng.random(len(xyxy)) < 0.5
    out[:, 0] -= grow * left
    out[:, 2] += grow * ~left
    if shrink > 0:  # drawn only when asked, so older recipes get the same boxes
        cut = rng.uniform(0.0, 0.4, len(xyxy)) * w * (rng.random(len(xyxy)) < shrink)
        right = rng.random(len(xyxy)) < 0.5
        out[:, 0] += cut * ~right
        out[:, 2] -= cut * right
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0, width[:, None])
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0, height[:, None])
    # an edge pair that crossed keeps a box of at least 2 px
    out[:, 2] = np.maximum(out[:, 2], out[:, 0] + 2)
    out[:, 3] = np.maximum(out[:, 3], out[:, 1] + 2)
    return out


def merged(rows: Rows, min_iou: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """What a detector that merges two overlapping UGVs into one box draws: for each overlapping pair in a frame,
    the union box and the row it would be matched to (the larger IoU with the union, at least `min_iou`; the
    nearer UGV as a rule). Returns (row indices, (K, 4) union boxes). Trained on with that row's heading, they
    teach the network which of two UGVs in one crop the box stands for."""
    from services.heading.tracker import iou_matrix

    idx: list[int] = []
    boxes: list[np.ndarray] = []
    for group in image_groups(rows):
        for k, a in enumerate(group):
            for b in group[k + 1 :]:
                ba, bb = rows.xyxy[a], rows.xyxy[b]
                if min(ba[2], bb[2]) <= max(ba[0], bb[0]) or min(ba[3], bb[3]) <= max(ba[1], bb[1]):
                    continue  # no overlap: a detector has no reason to merge them
                union = np.r_[np.minimum(ba[:2], bb[:2]), np.maximum(ba[2:], bb[2:])]
                ia, ib = iou_matrix(union[None], np.stack([ba, bb]))[0]
                if max(ia, ib) >= min_iou:
                    idx.append(int(a if ia >= ib else b))
                    boxes.append(union)
    return np.asarray(idx, int), np.asarray(boxes, float).reshape(-1, 4)


def hard_rows(rows: Rows) -> np.ndarray:
    """Rows of UGVs partly hidden behind something nearer yet not flagged (visible share HARD_VISIBLE down to the
    sim's occlusion flag): their box is the visible part only, so its centre is off the UGV's. They are 5-8 % of
    the rows and held the largest errors (seed 25, truth boxes: 0.76 and 0.75 deg at visible share 0.55-0.59);
    all False for a dataset without visible_frac."""
    vf = rows.extra.get("visible_frac")
    if vf is None:
        return np.zeros(len(rows), bool)
    return rows.clean & (vf < HARD_VISIBLE)


def aux_targets(rows: Rows) -> np.ndarray | None:
    """(N, 5) side targets for `--aux-weight`: the UGV's yaw against the line of sight, phi, as sin/cos of phi
    and of 2 phi (2 phi is what a front-back symmetric UGV shows), and its visible share. They tell the
    convolutions what moves the UGV's centre inside its box. None without the yaw columns; a dataset without
    visible_frac (the box-only synthetic one) counts every UGV as whole."""
    if "ugv_yaw_deg" not in rows.extra or "theta_deg" not in rows.extra:
        return None
    phi = np.radians(rows.extra["ugv_yaw_deg"] - rows.extra["theta_deg"])
    visible = rows.extra.get("visible_frac", np.ones(len(phi)))
    return np.stack([np.sin(phi), np.cos(phi), np.sin(2 * phi), np.cos(2 * phi), visible], 1)


AUX_MIRROR = np.array([-1.0, 1.0, -1.0, 1.0, 1.0])  # mirrored left-right, phi becomes -phi


def build(n_box: int, width: int = 32, aux: int = 0) -> Any:
    import torch
    from torch import nn

    class CropNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            w = width
            self.conv = nn.Sequential(
                nn.Conv2d(1, w // 2, 3, 2, 1),
                nn.ReLU(),  # (B, w/2, 24, 24)
                nn.Conv2d(w // 2, w, 3, 2, 1),
                nn.ReLU(),  # (B, w, 12, 12)
                nn.Conv2d(w, 2 * w, 3, 2, 1),
                nn.ReLU(),  # (B, 2w, 6, 6)
                nn.Conv2d(2 * w, 2 * w, 3, 1, 1),
                nn.ReLU(),
            )
            self.head = nn.Sequential(
                nn.Linear(2 * w * 4 + n_box, 128), nn.ReLU(), nn.Linear(128, 64), nn.ReLU(), nn.Linear(64, 1)
            )
            self.aux = nn.Linear(2 * w * 4, aux) if aux else None  # training only: not in forward or the ONNX

        def both(self, img: torch.Tensor, box: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor | None]:
            z = nn.functional.adaptive_avg_pool2d(self.conv(img), 2).flatten(1)  # (B, 2w*4): coarse layout kept
            heading = self.head(torch.cat([z, box], dim=1)).squeeze(1)  # (B,)
            return heading, (self.aux(z) if self.aux is not None else None)

        def forward(self, img: torch.Tensor, box: torch.Tensor) -> torch.Tensor:
            return self.both(img, box)[0]

    return CropNet()


def mirror(xyxy: np.ndarray, width: np.ndarray) -> np.ndarray:
    return np.stack([width - xyxy[:, 2], xyxy[:, 1], width - xyxy[:, 0], xyxy[:, 3]], axis=1)


def offset(features: str, box: np.ndarray) -> np.ndarray:
    """With `geo` features the network predicts the correction to the geometric baseline (see model.py)."""
    return ModelConfig(features, residual=features == "geo").offset_deg(box)


def run_net(net: Any, session: Any, img: np.ndarray, box: np.ndarray) -> np.ndarray:
    """A two-input network (`img`, `box`; the crop model's and the refiner's) on a batch, float64 out: in its
    ONNX Runtime session when there is one, else in torch without gradients, 512 at a time."""
    box = np.asarray(box, np.float32)
    if session is not None:
        return np.asarray(session.run(None, {"img": img, "box": box})[0], np.float64)
    import torch

    net.eval()
    with torch.no_grad():
        parts = [
            net(torch.from_numpy(img[k : k + 512]), torch.from_numpy(box[k : k + 512])) for k in range(0, len(img), 512)
        ]
    return torch.cat(parts).numpy().astype(np.float64)


class CropModel:
    def __init__(
        self,
        net: Any,
        norm: Normaliser,
        features: str,
        camera: Camera | None,
        session: Any = None,
        edge: str = "clip",
        pad: float = PAD,
        size: int = SIZE,
    ) -> None:
        self.net, self.norm, self.features, self.camera = net, norm, features, camera
        # How its training crops were cut (crop_box: border handling, context, side): `cut` and `crops` cut its
        # inputs the same way.
        self.edge, self.pad, self.size = edge, pad, size
        self.session = session  # an ONNX Runtime session of `net` (load_crop, when the .onnx is beside the .pt)
        self.cameras: list[Camera] | None = None  # per-row cameras (varied-pose evaluation), else `camera`
        # The box refiner (refiner.py) this model was trained to read its detector boxes through, or None.
        self.refiner: Any = None

    def read_boxes(self, img: np.ndarray, xyxy: np.ndarray) -> np.ndarray:
        """A frame's detector boxes as this model reads them: through its refiner when it has one."""
        return xyxy if self.refiner is None else self.refiner.refine(img, xyxy)

    def read_rows(self, rows: Rows, data_dir: str | Path, xyxy: np.ndarray) -> np.ndarray:
        """`read_boxes` for a dataset's rows (crops read from its images, cached)."""
        return xyxy if self.refiner is None else self.refiner.refine_rows(rows, data_dir, xyxy)

    def cut(self, img: np.ndarray, box: np.ndarray) -> np.ndarray:
        """One box's crop from a grayscale frame, as this model was trained on."""
        return crop_box(img, box, self.size, self.edge, self.pad)

    def crops(self, rows: Rows, data_dir: str | Path, xyxy: np.ndarray) -> np.ndarray:
        """Every row's crop from a dataset's images (cached, crops_for), as this model was trained on."""
        return crops_for(rows, data_dir, xyxy, self.size, CACHE, self.edge, self.pad)

    def _raw(self, xyxy: np.ndarray, rows: Rows | ImageSize) -> np.ndarray:
        if self.cameras is not None and self.features == "geo":
            w, h = rows.width, rows.height
            return np.concatenate(
                [box_features(xyxy[i], w[i], h[i], self.features, c) for i, c in enumerate(self.cameras)]
            )
        return box_features(xyxy, rows.width, rows.height, self.features, self.camera)

    def _box(self, xyxy: np.ndarray, rows: Rows | ImageSize) -> np.ndarray:
        return self.norm.x(self._raw(xyxy, rows))

    def predict(self, crops: np.ndarray, xyxy: np.ndarray, rows: Rows | ImageSize, tta: bool = True) -> np.ndarray:
        """(N, S, S) crops and their (N, 4) boxes -> (N,) degrees. With `tta`, the mirrored view goes through the
        network in the same batch (one call per frame: per-call overhead, not arithmetic, dominates 3 crops)."""
        n = len(crops)
        if n == 0:
            return np.zeros(0)
        views = [(crops, xyxy)]
        if tta:  # average with the mirrored view
            views.append((crops[:, :, ::-1], mirror(xyxy, rows.width)))
        raw = [self._raw(b, rows) for _, b in views]
        img = np.concatenate([c for c, _ in views])[:, None].astype(np.float32) / np.float32(255.0)
        # (B, 1, S, S) images in [0, 1] and (B, F) standardised box features -> (B,) standardised headings
        pred = run_net(self.net, self.session, np.ascontiguousarray(img), np.concatenate([self.norm.x(r) for r in raw]))
        outs = [
            sign * (self.norm.y_inverse(pred[k * n : (k + 1) * n]) + offset(self.features, r))
            for k, (sign, r) in enumerate(zip((1.0, -1.0), raw, strict=False))
        ]
        return np.asarray(np.mean(outs, axis=0), float)


def train_crop(
    crops: np.ndarray,
    xyxy: np.ndarray,
    y: np.ndarray,
    rows: Rows,
    features: str,
    camera: Camera | None,
    epochs: int = 30,
    lr: float = 2e-3,
    batch: int = 64,
    seed: int = 0,
    width: int = 32,
    aux_weight: float = 0.0,
) -> CropModel:
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    box = box_features(xyxy, rows.width, rows.height, features, camera)
    box_m = box_features(mirror(xyxy, rows.width), rows.width, rows.height, features, camera)
    y, y_m = y - offset(features, box), -y - offset(features, box_m)
    # The normaliser sees both views, so a mirrored sample is as typical as a plain one.
    norm = Normaliser.fit(np.concatenate([box, box_m]), np.concatenate([y, y_m]))
    norm.y_mean = 0.0
    aux = aux_targets(rows) if aux_weight > 0 else None
    if aux_weight > 0 and aux is None:
        raise ValueError("--aux-weight needs ugv_yaw_deg and theta_deg in frames.csv")
    net = build(box.shape[1], width, 0 if aux is None else aux.shape[1])
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    steps = epochs * math.ceil(len(y) / batch)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=steps, pct_start=0.15)
    img_all = crops.astype(np.float32) / 255.0
    for epoch in range(epochs):
        net.train()
        perm = rng.permutation(len(y))
        total = 0.0
        for s in range(0, len(y), batch):
            idx = perm[s : s + batch]
            flip = rng.random(len(idx)) < 0.5
            img = np.where(flip[:, None, None], img_all[idx][:, :, ::-1], img_all[idx])
            b = np.where(flip[:, None], box_m[idx], box[idx])
            t = np.where(flip, y_m[idx], y[idx])
            pred, side = net.both(torch.from_numpy(np.ascontiguousarray(img[:, None])), torch.from_numpy(norm.x(b)))
            loss = torch.nn.functional.mse_loss(pred, torch.from_numpy(norm.y(t)))
            if aux is not None:
                a = aux[idx] * np.where(flip[:, None], AUX_MIRROR, 1.0)
                loss = loss + aux_weight * torch.nn.functional.mse_loss(side, torch.from_numpy(a.astype(np.float32)))
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        log.info("crop epoch %d/%d  train mse (normalised) %.5f", epoch + 1, epochs, total / len(y))
    return CropModel(net, norm, features, camera)


def main(argv: list[str] | None = None) -> int:
    import argparse
    import json
    import time

    from services.heading.baseline import camera_for_dataset
    from services.heading.dataset import concat, load_rows
    from services.heading.features import NEEDS_CAMERA
    from services.heading.train import add_common_args, boxes_for, metrics

    p = argparse.ArgumentParser(prog="uavugv train heading-crop", description=__doc__)
    add_common_args(p, many=True)
    p.add_argument("--out", required=True)
    p.add_argument("--features", choices=["paper", "box", "geo"], default="box")
    p.add_argument("--epochs", type=positive_int, default=30)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--width", type=int, default=32)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--jitter", type=int, default=0, help="extra train copies of each truth box, moved (see jitter)")
    p.add_argument("--merge", action="store_true", help="extra train rows: overlapping UGVs' union boxes (see merged)")
    p.add_argument(
        "--hard",
        type=int,
        default=0,
        help=f"extra jittered train copies of partly hidden UGVs (visible share under {HARD_VISIBLE}, see hard_rows)",
    )
    p.add_argument("--edge", choices=EDGES, default="clip", help="crops at the image border: see crop_box")
    p.add_argument("--size", type=int, default=SIZE, help="side of the crop in pixels (a multiple of 8)")
    p.add_argument("--pad", type=float, default=PAD, help="context around each box in its crop, a share of its size")
    p.add_argument("--shrink", type=float, default=0.0, help="share of jittered boxes cut short on one side (jitter)")
    p.add_argument("--refiner", default=None, help="a box refiner (refiner.py) the detector boxes go through first")
    p.add_argument(
        "--more-detectors",
        default="",
        help="comma-separated detector weights whose matched boxes are added as train-only rows, like --jitter's",
    )
    p.add_argument(
        "--aux-weight",
        type=float,
        default=0.0,
        help="weight of the side loss on the UGV's yaw and visible share (see aux_targets); 0: off",
    )
    args = p.parse_args(argv)
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(levelname)s %(message)s")
    dirs = [d for d in args.data.split(",") if d]
    sources = [b for b in (args.boxes or "truth").split(",") if b]
    if not sources or any(b not in ("truth", "detector") for b in sources):
        raise SystemExit(f"--boxes {args.boxes}: truth, detector, or both comma-separated")
    more = [w for w in args.more_detectors.split(",") if w]
    missing = [w for w in more if not Path(w).exists()]
    if missing:
        raise SystemExit(f"--more-detectors: no such file {missing[0]}")
    parts, boxes, ok, images, tags = [], [], [], [], []

    def add(part: Rows, d: str, xyxy_d: np.ndarray, ok_d: np.ndarray, tag: str) -> None:
        """One set of training rows: the rows, their boxes, which are usable, their crops and where they came from."""
        parts.append(part)
        boxes.append(xyxy_d)
        ok.append(ok_d)
        images.append(crops_for(part, d, xyxy_d, args.size, CACHE, args.edge, args.pad))
        tags.append(np.full(len(part), tag))

    def refined(part: Rows, d: str, xyxy_d: np.ndarray, ok_d: np.ndarray) -> np.ndarray:
        """Detector boxes through the box refiner, when there is one (matched rows only)."""
        if refiner is None:
            return xyxy_d
        out = xyxy_d.copy()
        out[ok_d] = refiner.refine_rows(part.take(ok_d), d, xyxy_d[ok_d])
        return out

    camera = None
    refiner = None
    if args.refiner:
        from services.heading.refiner import load_refiner

        refiner = load_refiner(args.refiner)
    t0 = time.monotonic()
    for d in dirs:
        part = load_rows(d)
        cam_d = camera_for_dataset(d, int(part.width[0]), int(part.height[0]), args.fov_deg, args.pitch_deg)
        if camera is not None and cam_d != camera:
            raise SystemExit(f"{d}: its camera differs from {dirs[0]}'s; train on datasets with one C1 camera")
        camera = cam_d
        # With both sources each row appears twice: the detector's box teaches the model the box errors it
        # will see in service, the true box keeps rows the detector missed.
        for source in sources:
            xyxy_d, ok_d = boxes_for(part, d, source, args.detector_weights, args.second_pass)
            if source == "detector":  # the boxes the service will read, refined
                xyxy_d = refined(part, d, xyxy_d, ok_d)
            # (the val/test report below reads these refined boxes too: as the service would)
            add(part, d, xyxy_d, ok_d, source)
        rng = np.random.default_rng([args.seed, len(parts)])  # the same copies for the same seed and folders
        for _ in range(args.jitter):  # train-only extras: the report below reads the listed sources only
            moved = jitter(part.xyxy, part.width, part.height, rng, args.shrink)
            add(part, d, moved, np.ones(len(part), bool), "jitter")
        hard = part.take(hard_rows(part))
        for _ in range(args.hard):
            add(hard, d, jitter(hard.xyxy, hard.width, hard.height, rng), np.ones(len(hard), bool), "hard")
        if args.hard:
            log.info("%s: %d partly hidden rows, %d extra copies each", d, len(hard), args.hard)
        if args.merge:
            idx, union = merged(part)
            add(part.take(idx), d, union, np.ones(len(idx), bool), "merged")
            log.info("%s: %d merged-pair rows", d, len(idx))
        # A detector change moves the boxes of partly hidden and overlapping UGVs most, and a model trained on one
        # detector's boxes learns that detector's errors there: other detectors' boxes teach it more of them.
        for w in more:
            xyxy_m, ok_m = boxes_for(part, d, "detector", w, args.second_pass)
            add(part, d, refined(part, d, xyxy_m, ok_m), ok_m, "more-detector")
    rows, xyxy, matched, crops = concat(parts), np.concatenate(boxes), np.concatenate(ok), np.concatenate(images)
    tag = np.concatenate(tags)
    cam = camera if args.features in NEEDS_CAMERA else None
    keep = rows.clean & matched
    log.info("crops for %d rows from %d dataset(s) in %.0f s", len(rows), len(dirs), time.monotonic() - t0)
    tr = keep & (rows.split == "train")
    t0 = time.monotonic()
    model = train_crop(
        crops[tr],
        xyxy[tr],
        rows.heading_deg[tr],
        rows.take(tr),
        args.features,
        cam,
        args.epochs,
        args.lr,
        seed=args.seed,
        width=args.width,
        aux_weight=args.aux_weight,
    )
    model.edge, model.pad, model.size = args.edge, args.pad, args.size
    model.refiner = refiner
    report: dict[str, Any] = {
        "model": "crop",
        "features": args.features,
        "epochs": args.epochs,
        "train_s": round(time.monotonic() - t0, 1),
        "boxes": ",".join(sources),
        "data": dirs,
        "train_rows": int(tr.sum()),
        "jitter": args.jitter,
        "merge": args.merge,
        "hard": args.hard,
        "aux_weight": args.aux_weight,
        "edge": args.edge,
        "pad": args.pad,
        "size": args.size,
        "shrink": args.shrink,
        "refiner": args.refiner,
        "more_detectors": more,
    }
    for source in sources:
        for split in ("val", "test"):
            m = keep & (rows.split == split) & (tag == source)
            name = split if source == sources[-1] else f"{split}_{source}"  # the last source listed is the headline
            report[name] = metrics(model.predict(crops[m], xyxy[m], rows.take(m)), rows.heading_deg[m])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    save_crop(model, out / "heading_crop.pt", args.width, report)
    (out / "train.json").write_text(json.dumps(report, indent=2))
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())


def save_crop(model: CropModel, path: str | Path, width: int, metrics: dict[str, Any]) -> Path:
    """The checkpoint, and beside it its ONNX export (what load_crop runs when onnxruntime is there)."""
    import torch

    ckpt = {**net_record(model, width), "features": model.features, "size": model.size, "pad": model.pad,
            "edge": model.edge, "metrics": metrics}  # fmt: skip
    if model.refiner is not None:  # it travels with the model: a copy beside the checkpoint, named in it
        model.refiner.save_copy(Path(path).with_name(REFINER_FILE))
        ckpt["refiner"] = REFINER_FILE
    torch.save(ckpt, str(path))
    export_onnx(model.net, Path(path).with_suffix(".onnx"), len(FEATURE_SETS[model.features]), model.size)
    return Path(path)


def net_record(model: CropModel, width: int) -> dict[str, Any]:
    """What rebuilds one crop network: its weights, its scalings, and the shape `build` needs (save_crop, and
    each member of an ensemble)."""
    aux = 0 if model.net.aux is None else int(model.net.aux.out_features)
    return {"state": model.net.state_dict(), "normaliser": model.norm.to_dict(), "width": width, "aux": aux}


def rebuild(record: dict[str, Any], features: str) -> tuple[Any, Normaliser]:
    """The network and scalings of a net_record."""
    net = build(len(FEATURE_SETS[features]), int(record["width"]), int(record.get("aux", 0)))
    net.load_state_dict(record["state"])
    return net, Normaliser.from_dict(record["normaliser"])


def export_onnx(net: Any, path: Path, n_box: int, size: int = SIZE, output: str = "heading") -> Path:
    """A two-input network (`img` (n, 1, size, size), `box` (n, n_box); the crop model's, the refiner's, the pair
    splitter's) to ONNX, batch size free; `output`: its output's name."""
    import warnings

    import torch

    net.eval()
    example = (torch.zeros(2, 1, size, size), torch.zeros(2, n_box))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(
            net,
            example,
            str(path),
            input_names=["img", "box"],
            output_names=[output],
            dynamic_axes={"img": {0: "n"}, "box": {0: "n"}, output: {0: "n"}},
            dynamo=False,
        )
    return path


def onnx_session(path: str | Path, backend: str) -> Any:
    """An ONNX Runtime session (one thread) of the `.onnx` beside a checkpoint: with backend "onnx", or "auto"
    when the file is there; else None (torch)."""
    onnx = Path(path).with_suffix(".onnx")
    if not (backend == "onnx" or (backend == "auto" and onnx.exists())):
        return None
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    return ort.InferenceSession(str(onnx), opts, providers=["CPUExecutionProvider"])


def load_crop(path: str | Path, camera: Camera | None, backend: str = "auto", refiner: bool = True) -> CropModel:
    """`backend` auto: ONNX Runtime when `<name>.onnx` lies beside the checkpoint (0.8 against 2.6 ms per 3-crop
    frame with its mirror, measured idle), else torch. `refiner` False: leave out the box refiner the checkpoint
    names (to measure what it buys)."""
    import torch

    # One thread: on shared cores, more threads made a 3-crop frame 3x slower (24.7 vs 8.1 ms median, measured).
    torch.set_num_threads(1)
    ckpt = torch.load(str(path), map_location="cpu", weights_only=True)
    if "ensemble" in ckpt:  # several crop models averaged as one network (ensemble.py)
        from services.heading.ensemble import load_ensemble

        return load_ensemble(ckpt, Path(path), camera, backend)
    net, norm = rebuild(ckpt, ckpt["features"])
    session = onnx_session(path, backend)
    edge, pad, size = str(ckpt.get("edge", "clip")), float(ckpt.get("pad", PAD)), int(ckpt.get("size", SIZE))
    model = CropModel(net, norm, ckpt["features"], camera, session, edge, pad, size)
    if ckpt.get("refiner") and refiner:
        from services.heading.refiner import load_refiner

        model.refiner = load_refiner(Path(path).with_name(str(ckpt["refiner"])), backend)
    return model
