"""Is this detector box two UGVs? A small CNN that looks at a crop around each box, says whether it stands for
two overlapping UGVs, and if so where each one's box is; such a box is replaced by the two before the heading
model reads the boxes.

Why: when two UGVs overlap at nearly the same bearing, the detector often keeps one box round both (it scores
the union 3-6x higher than either UGV's own box, so the detector's own split, split.py, cannot fire). The box
is matched to one of the two and its heading is off by the gap between them: on six sets made after every
shipped model was chosen (`heading-fresh`), seven of v10's eight rows past 0.5 deg were such boxes (up to 1.92
deg), and on the held-out sets close 24's 2.58 deg. No crop model reads such a box right: which of the two it
stands for is all but a coin toss. The crop here is the refiner's wide one (half the box around it would show
a neighbour's edge; 0.3 is enough to see both ends of the pair), 64 px.

Trained on the detector's own boxes and on jittered true boxes and unions of overlapping pairs, each labelled
by its geometry against the frame's true boxes (`label_boxes`): two UGVs when the union of a pair matches it
clearly better than either UGV alone, one when a single UGV matches it, left out in between. The mirrored crop's
answer is averaged in (its left and right parts swap).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from services.heading.crop import crop_box, export_onnx, mirror, onnx_session, run_net
from services.heading.refiner import apply, box_inputs, mirror_offsets, offsets
from services.heading.refiner import build as refiner_net
from services.heading.tracker import iou_matrix

log = logging.getLogger("heading.pairs")
SIZE = 64
PAD = 0.3
THRESHOLD = 0.5  # a box is split when the network gives two UGVs at least this probability
MAX_SINGLE = 0.85  # a box fitting one UGV this well (IoU) is labelled that UGV's, however well a pair's union fits
MARGIN = 0.1  # how much better (IoU) a pair's union must fit a box than its best single UGV for the box to be two


def label_boxes(
    inp: np.ndarray, truth: np.ndarray, max_single: float = MAX_SINGLE, margin: float = MARGIN
) -> tuple[np.ndarray, np.ndarray]:
    """(M, 4) input boxes against one frame's (K, 4) true boxes -> labels (M,) 1 two UGVs, 0 not two (one UGV, or
    nothing: the detector's false positives must not come out doubled), -1 neither clearly, and (M, 2, 4) the two
    UGVs' boxes, left one first (zeros where the label is not 1)."""
    inp, truth = np.asarray(inp, float).reshape(-1, 4), np.asarray(truth, float).reshape(-1, 4)
    label = np.full(len(inp), -1, np.int64)
    parts = np.zeros((len(inp), 2, 4))
    if not len(inp):
        return label, parts
    if not len(truth):
        return np.zeros(len(inp), np.int64), parts
    single = iou_matrix(inp, truth).max(axis=1)
    best_pair = np.zeros(len(inp))
    for a in range(len(truth)):
        for b in range(a + 1, len(truth)):
            ta, tb = truth[a], truth[b]
            if min(ta[2], tb[2]) <= max(ta[0], tb[0]) or min(ta[3], tb[3]) <= max(ta[1], tb[1]):
                continue  # they do not overlap: no box stands for both
            union = np.r_[np.minimum(ta[:2], tb[:2]), np.maximum(ta[2:], tb[2:])]
            iu = iou_matrix(inp, union[None])[:, 0]
            better = iu > best_pair
            best_pair[better] = iu[better]
            left, right = (ta, tb) if ta[0] + ta[2] <= tb[0] + tb[2] else (tb, ta)
            parts[better] = np.stack([left, right])
    two = (best_pair >= 0.7) & (best_pair >= single + margin) & (single < max_single)
    one = ~two & (((single >= 0.5) & (best_pair < single + 0.05)) | (single < 0.05))
    label[two], label[one] = 1, 0
    parts[~two] = 0.0
    return label, parts


def build(width: int = 32) -> Any:
    """The box refiner's network (a 4x4 layout kept after pooling: where the parts are is where things are), with
    a logit for "two UGVs" and each part's four edges as offsets from the input box (refiner.offsets) out."""
    return refiner_net(width, outputs=9)


def mirror_out(out: np.ndarray) -> np.ndarray:
    """A mirrored crop's (N, 9) outputs seen from the unmirrored one: the parts swap and their offsets mirror."""
    right, left = out[:, 1:5], out[:, 5:9]  # the mirrored view's left part is the right one here
    return np.c_[out[:, :1], mirror_offsets(left), mirror_offsets(right)]


class PairSplitter:
    def __init__(self, net: Any, session: Any = None, width: int = 32, threshold: float = THRESHOLD) -> None:
        self.net, self.session, self.width, self.threshold = net, session, width, threshold
        self.path: Path | None = None

    def predict(
        self, crops: np.ndarray, xyxy: np.ndarray, w: np.ndarray, h: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(N, S, S) crops of (N, 4) boxes -> probability of two UGVs (N,), and the two parts' boxes (N, 2, 4)."""
        n = len(crops)
        if not n:
            return np.zeros(0), np.zeros((0, 2, 4))
        img = np.concatenate([crops, crops[:, :, ::-1]])[:, None].astype(np.float32) / np.float32(255.0)
        box = np.concatenate([box_inputs(xyxy, w, h), box_inputs(mirror(xyxy, w), w, h)])
        out = run_net(self.net, self.session, np.ascontiguousarray(img), box)
        out = (out[:n] + mirror_out(out[n:])) / 2
        prob = 1.0 / (1.0 + np.exp(-out[:, 0]))
        xyxy = np.asarray(xyxy, float)
        parts = np.stack([apply(xyxy, out[:, 1:5]), apply(xyxy, out[:, 5:9])], axis=1)
        return prob, parts

    def split(self, img: np.ndarray, dets: np.ndarray, min_score: float = 0.0) -> np.ndarray:
        """One grayscale frame's (n, 5+) detections (x1, y1, x2, y2, score, ...) -> the same with every box that
        stands for two UGVs replaced by the two, each with the box's score. Boxes scored under `min_score` are
        passed through unread. (Keeping the box and adding its parts ranked below it scored worse on mAP@0.5:
        detector HISTORY.md, thirty-sixth session.)"""
        dets = np.asarray(dets, float)
        read = np.flatnonzero(dets[:, 4] >= min_score) if len(dets) else np.zeros(0, int)
        if not len(read):
            return dets
        crops = np.stack([crop_box(img, b, SIZE, "fill", PAD) for b in dets[read, :4]])
        h, w = img.shape[:2]
        prob, parts = self.predict(crops, dets[read, :4], np.full(len(read), w), np.full(len(read), h))
        split = dict(zip(read[prob >= self.threshold].tolist(), parts[prob >= self.threshold], strict=True))
        out = []
        for k, d in enumerate(dets):
            if k not in split:
                out.append(d)
                continue
            for part in split[k]:
                out.append(np.r_[np.clip(part, 0, [w, h, w, h]), d[4:]])
        return np.asarray(out, float).reshape(-1, dets.shape[1])


def train_splitter(
    crops: np.ndarray,
    inp: np.ndarray,
    label: np.ndarray,
    parts: np.ndarray,
    w: np.ndarray,
    h: np.ndarray,
    epochs: int = 20,
    lr: float = 2e-3,
    batch: int = 128,
    seed: int = 0,
    width: int = 32,
) -> PairSplitter:
    import torch

    torch.set_num_threads(1)
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    box, box_m = box_inputs(inp, w, h), box_inputs(mirror(inp, w), w, h)
    target = np.c_[label, offsets(inp, parts[:, 0]), offsets(inp, parts[:, 1])].astype(np.float32)
    target_m = mirror_out(target).astype(np.float32)
    pos_weight = torch.tensor(max(1.0, float((label == 0).sum()) / max(1, int((label == 1).sum()))) ** 0.5)
    net = build(width)
    opt = torch.optim.AdamW(net.parameters(), lr=lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, max_lr=lr, total_steps=epochs * math.ceil(len(inp) / batch))
    for epoch in range(epochs):
        net.train()
        perm, total = rng.permutation(len(inp)), 0.0
        for s in range(0, len(inp), batch):
            idx = perm[s : s + batch]
            flip = rng.random(len(idx)) < 0.5
            img = np.where(flip[:, None, None], crops[idx][:, :, ::-1], crops[idx]).astype(np.float32) / 255.0
            b = np.where(flip[:, None], box_m[idx], box[idx])
            t = torch.from_numpy(np.where(flip[:, None], target_m[idx], target[idx]))
            pred = net(torch.from_numpy(np.ascontiguousarray(img[:, None])), torch.from_numpy(b))
            loss = torch.nn.functional.binary_cross_entropy_with_logits(pred[:, 0], t[:, 0], pos_weight=pos_weight)
            two = t[:, 0] > 0.5
            if bool(two.any()):  # where the parts are is learnt from the boxes of two UGVs only
                loss = loss + 4.0 * torch.nn.functional.smooth_l1_loss(pred[two, 1:], t[two, 1:], beta=0.05)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        log.info("pairs epoch %d/%d  train loss %.5f", epoch + 1, epochs, total / len(inp))
    return PairSplitter(net, width=width)


def save_splitter(model: PairSplitter, path: str | Path, metrics: dict[str, Any]) -> Path:
    """The checkpoint, and beside it its ONNX export (what load_splitter runs when onnxruntime is there)."""
    import torch

    ckpt = {"kind": "heading_pairs", "state": model.net.state_dict(), "width": model.width, "size": SIZE, "pad": PAD,
            "threshold": model.threshold, "metrics": metrics}  # fmt: skip
    torch.save(ckpt, str(path))
    export_onnx(model.net, Path(path).with_suffix(".onnx"), 4, SIZE, output="out")
    return Path(path)


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """A splitter checkpoint's dict (one splitter's, or an ensemble's: pairs_ensemble.py); ValueError if not one."""
    import torch

    ckpt = torch.load(str(path), map_location="cpu", weights_only=True)
    if ckpt.get("kind") != "heading_pairs":
        raise ValueError(f"{path}: not a heading pair-splitter checkpoint (kind {ckpt.get('kind')!r})")
    return ckpt


def rebuild(record: dict[str, Any]) -> Any:
    """One splitter's network from its `state` and `width` (a checkpoint, or one member of an ensemble)."""
    net = build(int(record["width"]))
    net.load_state_dict(record["state"])
    return net


def load_splitter(path: str | Path, backend: str = "auto") -> PairSplitter:
    import torch

    torch.set_num_threads(1)
    ckpt = read_checkpoint(path)
    if "ensemble" in ckpt:  # several splitters as one network (pairs_ensemble.py)
        from services.heading.pairs_ensemble import from_records

        net = from_records(ckpt["ensemble"])
    else:
        net = rebuild(ckpt)
    model = PairSplitter(net, onnx_session(path, backend), int(ckpt["width"]), float(ckpt["threshold"]))
    model.path = Path(path)
    return model
