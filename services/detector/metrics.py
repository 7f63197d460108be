"""Detection metrics with COCO's rules, so the figures can be checked against pycocotools:
greedy matching by descending score to the best unmatched ground truth, IoU thresholds 0.50:0.05:0.95,
precision envelope sampled at 101 recall points, at most `max_det` detections per image.

Precision and recall are reported at the confidence that maximises F1 (at IoU 0.5), as YOLOv5's val does.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)
RECALL_POINTS = np.linspace(0.0, 1.0, 101)


@dataclass
class DetectionMetrics:
    map50: float
    map50_95: float
    precision: float
    recall: float
    f1_conf: float
    images: int
    per_class_ap50: dict[int, float] = field(default_factory=dict)


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of xyxy boxes: (n, 4) x (m, 4) -> (n, m)."""
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(2)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    return inter / np.maximum(area_a[:, None] + area_b[None] - inter, 1e-12)


def overlapping(gt_xyxy: np.ndarray, min_iou: float = 0.1) -> np.ndarray:
    """Per label box, whether another label box in the same image overlaps it by IoU >= min_iou: the pairs a
    detector is apt to draw as one box."""
    if len(gt_xyxy) < 2:
        return np.zeros(len(gt_xyxy), bool)
    iou = box_iou(gt_xyxy, gt_xyxy)
    np.fill_diagonal(iou, 0.0)
    return iou.max(1) >= min_iou


def _match(
    det: np.ndarray, gt: np.ndarray, ignore: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """det (n, 4) sorted by descending score, gt (m, 4) -> (tp, ign), each (n, T) bool at each IoU threshold, and
    (n, T) the index of the ground truth each detection took (-1: none).

    `ignore` (m,) marks ground truths that count neither way (COCO's `ignore`): a detection takes the best free
    regular ground truth above the threshold; only when there is none may it take an ignored one, and it is then
    left out of the counts (ign) instead of being a false positive.
    """
    n_t = len(IOU_THRESHOLDS)
    tp = np.zeros((len(det), n_t), bool)
    ign = np.zeros((len(det), n_t), bool)
    which = np.full((len(det), n_t), -1)
    if not len(det) or not len(gt):
        return tp, ign, which
    ignored = np.zeros(len(gt), bool) if ignore is None else np.asarray(ignore, bool)
    ious = box_iou(det, gt)  # (n, m)
    taken = np.zeros((n_t, len(gt)), bool)
    thr = np.minimum(IOU_THRESHOLDS, 1 - 1e-10)[:, None]
    for d in range(len(det)):
        free = (ious[d][None] >= thr) & ~taken  # (T, m)
        for pool, out in ((~ignored, tp), (ignored, ign)):
            if not pool.any():
                continue
            cand = np.where(free & pool & ~(tp[d] | ign[d])[:, None], ious[d][None], -1.0)
            best = cand.argmax(1)
            ok = cand[np.arange(n_t), best] >= 0
            taken[np.nonzero(ok)[0], best[ok]] = True
            out[d] = ok
            which[d, ok] = best[ok]
    return tp, ign, which


def _ap(tp: np.ndarray, n_gt: int) -> float:
    """COCO AP from true-positive flags already sorted by descending score."""
    if n_gt == 0:
        return float("nan")
    if not len(tp):
        return 0.0
    ctp = np.cumsum(tp)
    cfp = np.cumsum(~tp)
    rc = ctp / n_gt
    pr = ctp / np.maximum(ctp + cfp, np.finfo(np.float64).eps)
    pr = np.maximum.accumulate(pr[::-1])[::-1]  # precision envelope
    idx = np.searchsorted(rc, RECALL_POINTS, side="left")
    q = np.where(idx < len(pr), pr[np.minimum(idx, len(pr) - 1)], 0.0)
    return float(q.mean())


def evaluate(
    preds: list[np.ndarray],
    gts: list[np.ndarray],
    max_det: int = 100,
    ignore: list[np.ndarray] | None = None,
) -> DetectionMetrics:
    """preds: per image (n, 6) x1, y1, x2, y2, score, class; gts: per image (m, 5) class, x1, y1, x2, y2;
    ignore: per image (m,) bool, ground truths that count neither as found nor as missed (see `_match`)."""
    if len(preds) != len(gts) or (ignore is not None and len(ignore) != len(gts)):
        raise ValueError("one prediction array (and ignore mask) per ground-truth image")
    classes = sorted({int(c) for g in gts for c in g[:, 0]})
    scores: dict[int, list[np.ndarray]] = {c: [] for c in classes}
    flags: dict[int, list[np.ndarray]] = {c: [] for c in classes}
    n_gt = dict.fromkeys(classes, 0)
    skips: dict[int, list[np.ndarray]] = {c: [] for c in classes}
    for i, (p, g) in enumerate(zip(preds, gts, strict=True)):
        ig = np.zeros(len(g), bool) if ignore is None else np.asarray(ignore[i], bool)
        for c in classes:
            gc, igc = g[g[:, 0] == c, 1:5], ig[g[:, 0] == c]
            n_gt[c] += int((~igc).sum())
            pc = p[p[:, 5] == c]
            pc = pc[np.argsort(-pc[:, 4], kind="mergesort")][:max_det]
            scores[c].append(pc[:, 4])
            tp, skip, _ = _match(pc[:, :4], gc, igc)
            flags[c].append(tp)
            skips[c].append(skip)
    ap = np.zeros((len(classes), len(IOU_THRESHOLDS)))
    curves = []
    for k, c in enumerate(classes):
        s = np.concatenate(scores[c]) if scores[c] else np.zeros(0)
        f = np.concatenate(flags[c]) if flags[c] else np.zeros((0, len(IOU_THRESHOLDS)), bool)
        sk = np.concatenate(skips[c]) if skips[c] else np.zeros((0, len(IOU_THRESHOLDS)), bool)
        order = np.argsort(-s, kind="mergesort")
        s, f, sk = s[order], f[order], sk[order]
        ap[k] = [_ap(f[~sk[:, t], t], n_gt[c]) for t in range(len(IOU_THRESHOLDS))]
        curves.append((s[~sk[:, 0]], f[~sk[:, 0], 0], n_gt[c]))
    p, r, conf = _best_f1(curves)
    return DetectionMetrics(
        map50=float(ap[:, 0].mean()) if classes else 0.0,
        map50_95=float(ap.mean()) if classes else 0.0,
        precision=p,
        recall=r,
        f1_conf=conf,
        images=len(gts),
        per_class_ap50={c: float(ap[k, 0]) for k, c in enumerate(classes)},
    )


def _best_f1(curves: list[tuple[np.ndarray, np.ndarray, int]]) -> tuple[float, float, float]:
    """Mean precision and recall over classes at the confidence threshold that maximises their F1."""
    if not curves:
        return 0.0, 0.0, 0.0
    grid = np.linspace(0, 1, 1001)
    ps, rs = [], []
    for s, tp, n_gt in curves:
        # Detections with score >= threshold: count them per grid point (scores are sorted descending).
        n = np.searchsorted(-s, -grid, side="right")
        ctp = np.concatenate(([0], np.cumsum(tp)))[n]
        ps.append(np.where(n > 0, ctp / np.maximum(n, 1), 1.0))
        rs.append(ctp / max(n_gt, 1))
    p, r = np.mean(ps, 0), np.mean(rs, 0)
    f1 = 2 * p * r / np.maximum(p + r, 1e-12)
    i = int(f1.argmax())
    return float(p[i]), float(r[i]), float(grid[i])


def label_matches(preds: list[np.ndarray], gts: list[np.ndarray], conf: float) -> list[np.ndarray]:
    """Per image, per label, the IoU of the detection it is matched to, 0 when missed: detections scoring at least
    `conf`, matched as `evaluate` matches them at IoU 0.5 (`_match`), whatever their class."""
    out = []
    for p, g in zip(preds, gts, strict=True):
        got = np.zeros(len(g))
        p = p[p[:, 4] >= conf]
        p = p[np.argsort(-p[:, 4], kind="mergesort"), :4]
        which = _match(p, g[:, 1:5])[2][:, 0]  # at IoU 0.5
        d = np.flatnonzero(which >= 0)
        if len(d):
            got[which[d]] = box_iou(p[d], g[which[d], 1:5]).diagonal()
        out.append(got)
    return out


def on_nothing(preds: list[np.ndarray], gts: list[np.ndarray], conf: float) -> tuple[int, int]:
    """(detections scoring at least `conf` that overlap no label at all, images with one): false positives
    proper, apart from duplicates and boxes that miss a UGV by too little, which mAP also charges."""
    boxes = images = 0
    for p, g in zip(preds, gts, strict=True):
        p = p[p[:, 4] >= conf, :4]
        if not len(p):
            continue
        stray = box_iou(p, g[:, 1:5]).max(axis=1) <= 0 if len(g) else np.ones(len(p), bool)
        boxes += int(stray.sum())
        images += int(stray.any())
    return boxes, images
