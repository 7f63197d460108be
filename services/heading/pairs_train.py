"""`uavugv train heading-pairs`: the pair splitter (pairs.py) trained on generated sets' detector and true boxes."""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from services.common.cli import positive_int, unit_interval
from services.heading.crop import crop_box, jitter
from services.heading.dataset import Rows, image_groups, load_rows
from services.heading.pairs import (
    MARGIN,
    MAX_SINGLE,
    PAD,
    SIZE,
    PairSplitter,
    label_boxes,
    save_splitter,
    train_splitter,
)
from services.heading.tracker import iou_matrix

log = logging.getLogger("heading.pairs")
HARD_UNION = 0.6  # a pair's union this close to one of its UGVs (IoU) is a hard one: one UGV mostly behind the other


def unions(truth: np.ndarray) -> np.ndarray:
    """(K, 4) true boxes of one frame -> the union box of every overlapping pair."""
    out = []
    for a in range(len(truth)):
        for b in range(a + 1, len(truth)):
            ta, tb = truth[a], truth[b]
            if min(ta[2], tb[2]) > max(ta[0], tb[0]) and min(ta[3], tb[3]) > max(ta[1], tb[1]):
                out.append(np.r_[np.minimum(ta[:2], tb[:2]), np.maximum(ta[2:], tb[2:])])
    return np.asarray(out, float).reshape(-1, 4)


def elsewhere(truth: np.ndarray, w: int, h: int, rng: np.random.Generator) -> np.ndarray:
    """Each true box moved to a random place in the frame: boxes of a UGV's size on the floor, walls and
    obstacles, the kind of box a false positive is (labelled not two where they touch no UGV)."""
    size = truth[:, 2:] - truth[:, :2]
    x = rng.uniform(0, np.maximum(w - size[:, 0], 1))
    y = rng.uniform(0, np.maximum(h - size[:, 1], 1))
    return np.stack([x, y, x + size[:, 0], y + size[:, 1]], axis=1)


def samples(
    rows: Rows,
    data_dir: str,
    dets: dict[str, list[list[float]]],
    copies: int,
    neg_keep: float,
    rng: np.random.Generator,
    hard_copies: int = 0,
    max_single: float = MAX_SINGLE,
    margin: float = MARGIN,
) -> dict[str, np.ndarray]:
    """Every frame's labelled boxes: the detector's (`det` True), then `copies` jittered copies of each overlapping
    pair's union (`hard_copies` more of a hard one, see HARD_UNION), one of each true box and each true box moved
    elsewhere; a share `neg_keep` of the synthetic boxes that are not two UGVs is kept. Labels: `label_boxes` with
    `max_single` and `margin`.

    Why hard ones may get more: the detector keeps one box round a pair mostly where one UGV hides most of the
    other, so its boxes of two lie 0.6-0.85 IoU from one UGV, where p3 finds 0.79-0.95 of the jittered unions of its
    held-back episodes but a third to three fifths of the detector's own. More of them moved that recall by no more
    than a seed does and scored no better on the tuning sets (heading HISTORY.md, thirty-ninth session): default 0."""
    out: dict[str, list[Any]] = {k: [] for k in ("crop", "inp", "label", "parts", "w", "h", "det", "train")}
    for g in image_groups(rows):
        truth, w, h = rows.xyxy[g], int(rows.width[g[0]]), int(rows.height[g[0]])
        det = np.asarray(dets.get(str(rows.image[g[0]]), []), float).reshape(-1, 5)[:, :4]
        u = unions(truth)
        n_copies = np.full(len(u), copies)
        if hard_copies and len(u):
            n_copies += hard_copies * (iou_matrix(u, truth).max(axis=1) >= HARD_UNION)
        m = int(n_copies.sum())
        synth = [jitter(np.repeat(u, n_copies, 0), np.full(m, w), np.full(m, h), rng)]
        synth.append(jitter(truth, np.full(len(truth), w), np.full(len(truth), h), rng))
        synth.append(elsewhere(truth, w, h, rng))
        inp = np.concatenate([det, *synth])
        is_det = np.arange(len(inp)) < len(det)
        label, parts = label_boxes(inp, truth, max_single, margin)
        keep = (label == 1) | ((label == 0) & (is_det | (rng.random(len(inp)) < neg_keep)))
        if not keep.any():
            continue
        img = cv2.imread(str(Path(data_dir) / str(rows.image[g[0]])), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise FileNotFoundError(f"cannot read {rows.image[g[0]]} under {data_dir}")
        out["crop"].append(np.stack([crop_box(img, b, SIZE, "fill", PAD) for b in inp[keep]]))
        for key, v in (("inp", inp), ("label", label), ("parts", parts), ("det", is_det)):
            out[key].append(v[keep])
        n = int(keep.sum())
        out["w"].append(np.full(n, w))
        out["h"].append(np.full(n, h))
        out["train"].append(np.full(n, rows.split[g[0]] == "train"))
    return {k: np.concatenate(v) for k, v in out.items()}


def report(model: PairSplitter, s: dict[str, np.ndarray]) -> dict[str, Any]:
    """On the detector's own boxes: how often a box of two UGVs is called two (recall), how often a box called
    two is one (precision), and how well the parts fit their UGVs (mean IoU of each with its true box)."""
    from services.heading.refiner import iou_pairs

    prob, parts = model.predict(s["crop"], s["inp"], s["w"], s["h"])
    two = s["label"] == 1

    def at(threshold: float) -> dict[str, Any]:
        said = prob >= threshold
        hit = said & two
        return {"called_two": int(said.sum()), "recall": float(hit.sum() / max(1, two.sum())),
                "precision": float(hit.sum() / max(1, said.sum()))}  # fmt: skip

    hit = (prob >= model.threshold) & two
    fit = [iou_pairs(parts[hit, k], s["parts"][hit, k]) for k in (0, 1)]
    # the trade-off a user moves with the heading service's pairs_threshold
    curve = {f"{t:g}": at(t) for t in (0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)}
    return {"boxes": int(len(two)), "two": int(two.sum()), **at(model.threshold),
            "parts_mean_iou": float(np.concatenate(fit).mean()) if hit.any() else float("nan"),
            "by_threshold": curve}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    from services.heading.detector_adapter import detect_images

    p = argparse.ArgumentParser(prog="uavugv train heading-pairs", description=__doc__)
    p.add_argument("--data", required=True, help="dataset folders with images, comma-separated")
    p.add_argument("--detector-weights", default=None, help="the detector whose boxes it reads (default: shipped)")
    p.add_argument("--out", required=True)
    p.add_argument("--epochs", type=positive_int, default=20)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--width", type=positive_int, default=32)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--copies", type=positive_int, default=2, help="jittered copies of each overlapping pair's union")
    p.add_argument(
        "--hard-copies",
        type=int,
        default=0,
        help=f"extra jittered copies of each hard pair's union (IoU >= {HARD_UNION} with one of its UGVs)",
    )
    p.add_argument(
        "--max-single",
        type=unit_interval,
        default=MAX_SINGLE,
        help="a box fitting one UGV at this IoU or more is labelled that UGV's, not two (label_boxes)",
    )
    p.add_argument(
        "--margin",
        type=unit_interval,
        default=MARGIN,
        help="how much better a pair's union must fit a box than one UGV for the box to be two (label_boxes)",
    )
    p.add_argument("--neg-keep", type=float, default=0.3, help="share of the jittered one-UGV boxes kept")
    args = p.parse_args(argv)
    if args.hard_copies < 0:
        raise SystemExit("--hard-copies: 0 or more")
    logging.basicConfig(level="INFO", format="%(asctime)s %(name)s %(levelname)s %(message)s")
    dirs = [d for d in args.data.split(",") if d]
    if not dirs:
        raise SystemExit("--data: at least one dataset folder")
    t0 = time.monotonic()
    parts = []
    for k, d in enumerate(dirs):
        rows = load_rows(d)
        dets = detect_images(d, sorted(set(rows.image.tolist())), args.detector_weights, True)
        parts.append(
            samples(
                rows,
                d,
                dets,
                args.copies,
                args.neg_keep,
                np.random.default_rng([args.seed, k]),
                args.hard_copies,
                args.max_single,
                args.margin,
            )
        )
        s = parts[-1]
        log.info("%s: %d boxes, %d of two UGVs (%.0f s)", d, len(s["label"]), int((s["label"] == 1).sum()),
                 time.monotonic() - t0)  # fmt: skip
    s = {key: np.concatenate([q[key] for q in parts]) for key in parts[0]}
    tr = s["train"]
    t0 = time.monotonic()
    model = train_splitter(s["crop"][tr], s["inp"][tr], s["label"][tr], s["parts"][tr], s["w"][tr], s["h"][tr],
                           epochs=args.epochs, lr=args.lr, seed=args.seed, width=args.width)  # fmt: skip
    held = {key: v[~tr & s["det"]] for key, v in s.items()}
    summary = {"model": "heading_pairs", "data": dirs, "epochs": args.epochs, "seed": args.seed, "copies": args.copies,
               "hard_copies": args.hard_copies,
               "max_single": args.max_single,
               "margin": args.margin,
               "neg_keep": args.neg_keep, "width": args.width, "train_boxes": int(tr.sum()),
               "train_two": int((s["label"][tr] == 1).sum()), "train_s": round(time.monotonic() - t0, 1),
               "val_test_detector_boxes": report(model, held)}  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    save_splitter(model, out / "heading_pairs.pt", summary)
    (out / "train.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
