"""Detector boxes for the offline heading tools (`--boxes detector`), as in the paper: features from detections.

This is the one place heading code touches the detector package, and only offline: training and evaluation
may run the detector's inference module through this small function; the heading *service* never imports it
(it receives Detections over Zenoh). Results are cached per dataset and weights under runs/.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from services.common.files import write_whole
from services.heading.dataset import Rows
from services.heading.tracker import iou_matrix

log = logging.getLogger(__name__)
MATCH_IOU = 0.5
CACHE = Path("runs/heading_det_cache")


def detect_images(
    data_dir: str | Path,
    images: list[str],
    weights: str | None,
    second_pass: bool = True,
    pairs: str | None = None,
    pairs_threshold: float | None = None,
) -> dict[str, list[list[float]]]:
    """image path (relative to data_dir) -> detections [[x1, y1, x2, y2, score], ...] in source pixels.
    `second_pass`: the detector's second pass on full-resolution crops (refine.py), on here by default as in
    `eval detector`; the live detector service runs without it unless its `refine` setting is on. The flip
    test-time augmentation and merge-NMS follow the detector service's settings (`tta`, `merge_iou`; env
    UAVUGV_DETECTOR_TTA / UAVUGV_DETECTOR_MERGE_IOU), so the boxes are the ones the service would give.
    `pairs`: a pair splitter (pairs.py) the boxes then go through, as the heading service's do (pair_splitter);
    cached beside the detector's own boxes, which stay cached as they are; `pairs_threshold`: the probability it
    splits at (None: its own)."""
    from services.detector.infer import Detector  # offline tool only: see the module docstring
    from services.detector.refine import DEFAULT_REFINE
    from services.detector.settings import DetectorSettings
    from services.runtime.settings import build_settings

    s = build_settings(DetectorSettings, "detector", {})
    det = Detector(weights, refine=DEFAULT_REFINE if second_pass else None, tta=s.tta, merge_iou=s.merge_iou)
    # The weights' content, not only their path: new weights exported over the shipped file must not meet old boxes.
    digest = hashlib.sha1(Path(det.weights).read_bytes()).hexdigest()
    # And the set's labels' content: a set drawn again into the same folder (a changed recipe) must not meet
    # the old set's boxes either.
    labels = hashlib.sha1((Path(data_dir) / "frames.csv").read_bytes()).hexdigest()
    key = hashlib.sha1(
        f"{Path(data_dir).resolve()}|{labels}|{digest}|{det.refine}|{det.split}|{len(images)}{_options(det)}".encode()
    ).hexdigest()[:16]

    def detected() -> dict[str, list[list[float]]]:
        return _cached(CACHE / f"{key}.json", lambda: _detect(det, data_dir, images))

    if pairs is None:
        return detected()
    split_digest = hashlib.sha1(Path(pairs).read_bytes()).hexdigest()[:16]  # its content, as for the weights
    at = "" if pairs_threshold is None else f"-at{pairs_threshold:g}"
    return _cached(
        CACHE / f"{key}.pairs-{split_digest}{at}.json", lambda: _split(data_dir, detected(), pairs, pairs_threshold)
    )


def _cached(path: Path, make: Any) -> dict[str, list[list[float]]]:
    if path.exists():
        return dict(json.loads(path.read_text()))
    out: dict[str, list[list[float]]] = make()
    CACHE.mkdir(parents=True, exist_ok=True)
    write_whole(path, lambda tmp: tmp.write_text(json.dumps(out)))  # two trainings may start together on one set
    return out


def _detect(det: Any, data_dir: str | Path, images: list[str]) -> dict[str, list[list[float]]]:
    import cv2

    out: dict[str, list[list[float]]] = {}
    for k in range(0, len(images), 16):
        chunk = images[k : k + 16]
        frames = [cv2.imread(str(Path(data_dir) / p), cv2.IMREAD_GRAYSCALE) for p in chunk]
        missing = [p for p, f in zip(chunk, frames, strict=True) if f is None]
        if missing:
            raise FileNotFoundError(f"cannot read {missing[0]} under {data_dir}")
        for p, d in zip(chunk, det(frames), strict=True):
            out[p] = [[float(v) for v in row[:5]] for row in d]
        if k % 800 == 0:
            log.info("detector: %d/%d images", k, len(images))
    return out


def _split(
    data_dir: str | Path, dets: dict[str, list[list[float]]], pairs: str, threshold: float | None
) -> dict[str, list[list[float]]]:
    """Every box round two UGVs replaced by the two (pairs.py); frames without detections are not read."""
    import cv2

    from services.heading.pairs import load_splitter

    splitter = load_splitter(pairs)
    if threshold is not None:
        splitter.threshold = threshold
    out = {}
    for image, d in dets.items():
        img = cv2.imread(str(Path(data_dir) / image), cv2.IMREAD_GRAYSCALE) if d else None
        out[image] = splitter.split(img, np.asarray(d, float)).tolist() if img is not None else d
    return out


def _options(det: Any) -> str:
    """The cache key's part for options added later: empty at their defaults, so earlier caches stay valid."""
    return f"|tta={det.tta}|merge={det.merge_iou}" if (det.tta or det.merge_iou) else ""


def matched_detections(
    rows: Rows, data_dir: str | Path, weights: str | None, second_pass: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Each ground-truth row's best detection in its image by IoU (one detection per UGV, greedy by IoU);
    rows with no detection at IoU >= 0.5 are marked unmatched (counted as `missed`, never dropped silently)."""
    images = sorted(set(rows.image.tolist()))
    dets = detect_images(data_dir, images, weights, second_pass, pair_splitter(), pair_threshold())
    xyxy = rows.xyxy.copy()
    matched = np.zeros(len(rows), bool)
    for image in images:
        idx = np.flatnonzero(rows.image == image)
        d = _detections(dets, image)
        for r, c in match_image(rows.xyxy[idx], d):
            xyxy[idx[r]] = d[c, :4]
            matched[idx[r]] = True
    return xyxy, matched


def extra_detections(
    rows: Rows, data_dir: str | Path, weights: str | None, second_pass: bool = True
) -> dict[str, tuple[int, int]]:
    """image -> (its detections that match no labelled UGV, the part of them that touches none at all), by the
    same greedy pass as matched_detections. The first holds duplicates, pieces of a UGV cut in two by what hides
    it, and boxes too far off a UGV to match; the second, false positives proper. The heading figures score
    matched rows only, so without these counts a detector change that adds boxes (a looser NMS, a lower conf)
    would look free."""
    images = sorted(set(rows.image.tolist()))
    dets = detect_images(data_dir, images, weights, second_pass, pair_splitter(), pair_threshold())  # cached
    out = {}
    for image in images:
        d, truth = _detections(dets, image), rows.xyxy[rows.image == image]
        used = {c for _, c in match_image(truth, d)}
        rest = [c for c in range(len(d)) if c not in used]
        touches = iou_matrix(d[rest, :4], truth).max(axis=1) > 0 if rest and len(truth) else np.zeros(len(rest), bool)
        out[image] = (len(rest), int((~touches).sum()))
    return out


def pair_splitter() -> str | None:
    """The pair splitter the offline tools apply to the detector's boxes, by the heading service's settings
    (`pairs`, `pairs_weights`, env UAVUGV_HEADING_PAIRS[_WEIGHTS]); None when it runs none."""
    from services.heading.core import pairs_path
    from services.heading.settings import HeadingSettings
    from services.runtime.settings import build_settings

    found = pairs_path(build_settings(HeadingSettings, "heading", {}), live=False)
    return None if found is None else str(found)


def pair_threshold() -> float | None:
    """The probability the offline tools' pair splitter splits at (`pairs_threshold`); None: the splitter's own."""
    from services.heading.settings import HeadingSettings
    from services.runtime.settings import build_settings

    return build_settings(HeadingSettings, "heading", {}).pairs_threshold


def _detections(dets: dict[str, list[list[float]]], image: str) -> np.ndarray:
    return np.asarray(dets.get(image, []), float).reshape(-1, 5)


def match_image(truth: np.ndarray, d: np.ndarray) -> list[tuple[int, int]]:
    """(truth index, detection index) pairs at IoU >= MATCH_IOU, greedy by IoU, each box used once."""
    if not len(truth) or not len(d):
        return []
    iou = iou_matrix(truth, d[:, :4])
    pairs = []
    while True:
        r, c = np.unravel_index(np.argmax(iou), iou.shape)
        if iou[r, c] < MATCH_IOU:
            return pairs
        pairs.append((int(r), int(c)))
        iou[r, :], iou[:, c] = -1, -1
