"""Our COCO-style mAP against pycocotools on the same fixture predictions, plus the easy cases."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pytest

from services.detector.metrics import box_iou, evaluate


def _fixture(seed: int = 0, n_images: int = 40) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Jittered ground truth (some missed, some with the wrong class) plus random false positives."""
    rng = np.random.default_rng(seed)
    preds, gts = [], []
    for _ in range(n_images):
        m = int(rng.integers(0, 6))
        xy = rng.uniform(0, 500, (m, 2))
        g = np.c_[rng.integers(0, 2, m), xy, xy + rng.uniform(10, 120, (m, 2))]
        rows = []
        for c, *box in g:
            if rng.random() < 0.85:
                b = np.array(box) + rng.normal(0, rng.uniform(1, 15), 4)
                rows.append([*b, rng.uniform(0.2, 1), c if rng.random() < 0.9 else 1 - c])
        for _ in range(int(rng.integers(0, 8))):
            xy2 = rng.uniform(0, 500, 2)
            rows.append([*xy2, *(xy2 + rng.uniform(10, 120, 2)), rng.uniform(0, 0.7), rng.integers(0, 2)])
        p = np.array(rows, float).reshape(-1, 6)
        p[:, 2:4] = np.maximum(p[:, 2:4], p[:, :2] + 1)
        preds.append(p)
        gts.append(g.reshape(-1, 5))
    return preds, gts


def _coco(
    preds: list[np.ndarray], gts: list[np.ndarray], ignore: list[np.ndarray] | None = None
) -> tuple[float, float]:
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    class IgnoringEval(COCOeval):  # type: ignore[misc]
        # pycocotools reads `ignore` only from iscrowd (which also changes the IoU); set it after _prepare so
        # flagged boxes keep the plain IoU and get COCO's ignore matching, as ours do.
        def _prepare(self) -> None:
            super()._prepare()
            for anns in self._gts.values():
                for a in anns:
                    a["ignore"] = int(a["flag"])

    anns = [
        {
            "id": k + 1,
            "image_id": i,
            "category_id": int(c),
            "bbox": [x1, y1, x2 - x1, y2 - y1],
            "area": (x2 - x1) * (y2 - y1),
            "iscrowd": 0,
            "flag": bool(f),
        }
        for k, (i, (c, x1, y1, x2, y2), f) in enumerate(
            (i, row, f)
            for i, g in enumerate(gts)
            for row, f in zip(g, np.zeros(len(g), bool) if ignore is None else ignore[i], strict=True)
        )
    ]
    gt = COCO()
    gt.dataset = {
        "images": [{"id": i} for i in range(len(gts))],
        "annotations": anns,
        "categories": [{"id": 0}, {"id": 1}],
    }
    dets = [
        {"image_id": i, "category_id": int(c), "bbox": [x1, y1, x2 - x1, y2 - y1], "score": s}
        for i, p in enumerate(preds)
        for x1, y1, x2, y2, s, c in p
    ]
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        ev = IgnoringEval(gt, gt.loadRes(dets), "bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return float(ev.stats[1]), float(ev.stats[0])


@pytest.mark.parametrize("seed", [0, 1])
def test_map_matches_pycocotools(seed: int) -> None:
    pytest.importorskip("pycocotools")
    preds, gts = _fixture(seed)
    ours = evaluate(preds, gts)
    ref50, ref50_95 = _coco(preds, gts)
    assert 0.05 < ours.map50 < 0.95  # a fixture that exercises misses, false positives and wrong classes
    assert ours.map50 == pytest.approx(ref50, abs=1e-9)
    assert ours.map50_95 == pytest.approx(ref50_95, abs=1e-9)


def test_perfect_and_empty() -> None:
    g = [np.array([[0, 10, 10, 50, 60], [0, 100, 100, 140, 180]], float)]
    p = [np.c_[g[0][:, 1:], [0.9, 0.8], [0, 0]]]
    m = evaluate(p, g)
    assert m.map50 == 1.0 and m.map50_95 == 1.0 and m.precision == 1.0 and m.recall == 1.0
    none = evaluate([np.zeros((0, 6))], g)
    assert none.map50 == 0.0 and none.recall == 0.0
    assert box_iou(g[0][:, 1:], g[0][:, 1:]).diagonal().tolist() == [1.0, 1.0]


@pytest.mark.parametrize("seed", [0, 1])
def test_ignored_boxes_match_pycocotools(seed: int) -> None:
    pytest.importorskip("pycocotools")
    preds, gts = _fixture(seed)
    rng = np.random.default_rng(100 + seed)
    ignore = [rng.random(len(g)) < 0.3 for g in gts]
    ours = evaluate(preds, gts, ignore=ignore)
    ref50, ref50_95 = _coco(preds, gts, ignore)
    assert ours.map50 == pytest.approx(ref50, abs=1e-9)
    assert ours.map50_95 == pytest.approx(ref50_95, abs=1e-9)
    assert ours.map50 != pytest.approx(evaluate(preds, gts).map50, abs=1e-6)


def test_a_detection_on_an_ignored_box_counts_neither_way() -> None:
    g = [np.array([[0, 10, 10, 50, 60], [0, 100, 100, 140, 180]], float)]
    on_b, on_a = [100, 100, 140, 180, 0.9, 0], [10, 10, 50, 60, 0.8, 0]
    p = [np.array([on_b, on_a], float)]
    ignored = evaluate(p, g, ignore=[np.array([False, True])])
    assert ignored.map50 == 1.0 and ignored.precision == 1.0 and ignored.recall == 1.0
    dropped = evaluate(p, [g[0][:1]])  # removing the box instead leaves its detection a false positive
    assert dropped.map50 < 1.0
    # A detection overlapping both takes the regular box, even where the ignored one overlaps it more.
    g2 = [np.array([[0, 0, 0, 100, 100], [0, 10, 0, 110, 100]], float)]
    p2 = [np.array([[8, 0, 108, 100, 0.9, 0]], float)]
    assert evaluate(p2, g2, ignore=[np.array([False, True])]).map50 == 1.0
    assert evaluate(p2, g2, ignore=[np.array([True, False])]).map50 == 1.0


def test_flags_come_from_the_sims_frames_csv(tmp_path: Path) -> None:
    from services.detector.evaluate import label_flags

    def flagged(image: Path, boxes: np.ndarray) -> np.ndarray | None:
        flags = label_flags(image, boxes)
        return None if flags is None else flags[0] | flags[1]

    (tmp_path / "images" / "test").mkdir(parents=True)
    image = tmp_path / "images" / "test" / "000000.png"
    (tmp_path / "frames.csv").write_text(
        "frame,split,image,x1,y1,x2,y2,occluded,cut_off\n"
        "0,test,images/test/000000.png,10,10,50,60,0,0\n"
        "0,test,images/test/000000.png,100,100,140,180,1,0\n"
        "1,test,images/test/000001.png,0,5,30,40,0,1\n"
    )
    labels = np.array([[100.5, 99.5, 140, 180.5], [10, 10, 50.5, 60]])  # label order differs, boxes rounded
    assert flagged(image, labels).tolist() == [True, False]
    assert [f.tolist() for f in label_flags(image, labels)] == [[True, False], [False, False]]  # occluded, cut off
    assert flagged(image.parent / "000001.png", np.array([[0, 5, 30, 40.0]])).tolist() == [True]
    assert flagged(image.parent / "000002.png", np.zeros((0, 4))).tolist() == []  # a frame without UGVs
    (tmp_path / "other" / "images" / "test").mkdir(parents=True)
    assert flagged(tmp_path / "other" / "images" / "test" / "x.png", labels) is None  # no frames.csv


def test_overlapping_marks_both_boxes_of_a_pair() -> None:
    from services.detector.evaluate import overlapping

    gt = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [40, 40, 50, 50]], float)  # first two: IoU 1/3
    assert overlapping(gt).tolist() == [True, True, False]
    assert overlapping(gt, min_iou=0.5).tolist() == [False, False, False]
    assert overlapping(gt[:1]).tolist() == [False]


def test_eval_reports_every_key_and_each_label_group(tmp_path: Path) -> None:
    import torch
    from detector_synth import make_dataset

    from services.common.checkpoint import save_checkpoint
    from services.detector.data import list_split, read_labels, xywhn_to_xyxy
    from services.detector.evaluate import run_eval
    from services.detector.model import YOLO, config_for

    data = make_dataset(tmp_path / "d", n_train=1, n_val=3, size=96)
    lines = ["frame,split,image,x1,y1,x2,y2,occluded,cut_off"]
    for k, p in enumerate(list_split(str(data), "test")):
        for j, box in enumerate(xywhn_to_xyxy(read_labels(p)[:, 1:], 96, 96)):
            occ, cut = (1, 0) if j == 1 else (0, 1) if j == 2 else (0, 0)
            lines.append(f"{k},test,images/test/{p.name},{','.join(f'{v:.1f}' for v in box)},{occ},{cut}")
    (data / "frames.csv").write_text("\n".join(lines) + "\n")
    torch.manual_seed(0)
    model = YOLO(config_for("tiny")).eval()
    w = save_checkpoint(tmp_path / "t.pt", "detector", model.state_dict(), model.cfg.to_dict(), {"imgsz": 64}, {})
    r = run_eval(str(data), str(w), "test", 64, "torch", 1)
    for key in ("map50", "map50_95", "precision", "recall", "images", "ms_per_image", "map50_unflagged", "groups"):
        assert key in r
    assert set(r["on_nothing"]) == {"0.25", "0.6"} and r["on_nothing"]["0.6"]["images"] <= 3
    flagged = sum(r["groups"].get(g, {}).get("boxes", 0) for g in ("occluded", "cut_off"))
    assert r["images"] == 3 and flagged == r["flagged_boxes"] > 0
    assert r["groups"]["clean"]["boxes"] <= r["boxes"] - flagged
    assert all(0 <= g["recall"] <= 1 for g in r["groups"].values())


def test_label_matches_greedy_by_score() -> None:
    from services.detector.metrics import label_matches

    gt = np.array([[0, 0, 0, 10, 10], [0, 20, 0, 30, 10]], float)
    # the best-scoring box takes the first label; a weaker duplicate of it finds that label taken
    pred = np.array([[0, 0, 10, 10, 0.9, 0], [1, 0, 11, 10, 0.8, 0], [20, 0, 30, 10, 0.1, 0]], float)
    got = label_matches([pred], [gt], conf=0.5)[0]
    assert got[0] == 1.0 and got[1] == 0.0  # the second label's box is under the confidence
    assert label_matches([pred], [gt], conf=0.05)[0].tolist() == [1.0, 1.0]


def test_on_nothing_counts_confident_boxes_touching_no_label() -> None:
    from services.detector.metrics import on_nothing

    g = np.array([[0, 10, 10, 50, 50]], float)
    p = np.array(
        [
            [12, 12, 50, 50, 0.9, 0],  # the UGV
            [40, 40, 90, 90, 0.9, 0],  # overlaps it a little: a near miss, not a phantom
            [200, 200, 260, 260, 0.7, 0],  # on nothing
            [300, 300, 320, 320, 0.3, 0],  # on nothing, below 0.6
        ]
    )
    empty = np.zeros((0, 5))
    assert on_nothing([p, p], [g, empty], 0.6) == (1 + 3, 2)
    assert on_nothing([p], [g], 0.25) == (2, 1)
    assert on_nothing([p[:2]], [g], 0.25) == (0, 0)
