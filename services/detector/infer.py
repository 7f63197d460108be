"""Inference: letterbox, the network (ONNX Runtime on CPU with 2 threads, CUDA when the provider exists, eager
PyTorch as the fallback), confidence filter, NMS, boxes back in source-image pixels.

A checkpoint (.pt) is self-contained (weights + model config + the train config with its imgsz); `export_onnx`
writes the same network with a dynamic batch axis and the input size in the ONNX metadata.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from services.common.checkpoint import load_checkpoint as common_load
from services.detector.data import letterbox
from services.detector.metrics import box_iou
from services.detector.model import YOLO, ModelConfig
from services.detector.refine import DEFAULT_REFINE, RefineConfig, refine
from services.detector.split import DEFAULT_SPLIT, SplitConfig, split_merged

log = logging.getLogger(__name__)
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_ONNX = WEIGHTS_DIR / "detector.onnx"
DEFAULT_CKPT = WEIGHTS_DIR / "detector.pt"


def load_checkpoint(path: str | Path) -> tuple[YOLO, dict[str, Any]]:
    """Rebuild the (EMA) model from a checkpoint alone; returns it in eval mode with the checkpoint dict."""
    ckpt = common_load(path, "detector")
    model = YOLO(ModelConfig.from_dict(ckpt["model_config"]))
    model.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in ckpt["state_dict"].items()})
    return model.eval(), ckpt


def checkpoint_imgsz(ckpt: dict[str, Any]) -> int:
    return int(ckpt.get("train_config", {}).get("imgsz", 320))


def export_onnx(model: YOLO, imgsz: int, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
    import onnx

    path = Path(path)
    model = model.eval()
    x = torch.zeros(1, model.cfg.in_channels, imgsz, imgsz)
    torch.onnx.export(
        model,
        (x,),
        str(path),
        input_names=["images"],
        output_names=["preds"],
        # Batch and size are dynamic: the same file serves a fleet batch and the size-vs-mAP frontier.
        dynamic_axes={"images": {0: "batch", 2: "height", 3: "width"}, "preds": {0: "batch", 1: "boxes"}},
        opset_version=17,
        dynamo=False,
    )
    m = onnx.load(str(path))
    info = {"imgsz": imgsz, "names": list(model.cfg.names), "model_config": model.cfg.to_dict(), **(meta or {})}
    m.metadata_props.add(key="uavugv", value=json.dumps(info))
    onnx.save(m, str(path))
    return path


def nms(boxes: np.ndarray, iou: float, max_det: int) -> np.ndarray:
    """Greedy NMS over xyxy boxes already sorted by descending score; returns kept indices."""
    x1, y1, x2, y2 = boxes.T
    area = (x2 - x1) * (y2 - y1)
    rest = np.arange(len(boxes))
    keep = []
    while len(rest) and len(keep) < max_det:
        i, rest = rest[0], rest[1:]
        keep.append(i)
        w = (np.minimum(x2[i], x2[rest]) - np.maximum(x1[i], x1[rest])).clip(0)
        h = (np.minimum(y2[i], y2[rest]) - np.maximum(y1[i], y1[rest])).clip(0)
        inter = w * h
        rest = rest[inter / (area[i] + area[rest] - inter + 1e-9) <= iou]
    return np.asarray(keep, np.int64)


def nms_postprocess(
    pred: np.ndarray,
    conf: float = 0.25,
    iou: float = 0.45,
    max_det: int = 300,
    max_nms: int = 3000,
    split: SplitConfig | None = None,
    merge_iou: float = 0.0,
) -> list[np.ndarray]:
    """pred (B, N, 5+nc) decoded network output -> per image (n, 6) x1, y1, x2, y2, score, class (input px).
    `split`: boxes spanning two overlapping UGVs are replaced by the two (split.py); None: plain NMS.
    `merge_iou` > 0: each kept box becomes the score-weighted mean of the candidates of its class that overlap it
    at more than this IoU (merge-NMS), its score unchanged; 0: the kept candidate as it is."""
    out = []
    nc = pred.shape[2] - 5
    for p in pred:
        if nc > 1:
            cls_scores = p[:, 5:] * p[:, 4:5]
            cls = cls_scores.argmax(1)
            score = cls_scores[np.arange(len(p)), cls]
        else:
            cls, score = np.zeros(len(p), np.int64), p[:, 4]
        keep = score > conf
        p, score, cls = p[keep], score[keep], cls[keep]
        if not len(p):
            out.append(np.zeros((0, 6), np.float32))
            continue
        order = np.argsort(-score, kind="stable")[:max_nms]
        p, score, cls = p[order], score[order], cls[order]
        xyxy = np.c_[p[:, 0] - p[:, 2] / 2, p[:, 1] - p[:, 3] / 2, p[:, 0] + p[:, 2] / 2, p[:, 1] + p[:, 3] / 2]
        idx = nms(
            xyxy + (cls * 8192.0)[:, None], iou, max_det
        )  # class offset: boxes of different classes never overlap
        if split is not None and nc == 1:
            idx = split_merged(xyxy, score, idx, iou, split)[:max_det]
        kept = xyxy[idx]
        if merge_iou > 0 and len(idx):
            kept = merge_boxes(kept, cls[idx], xyxy, score, cls, merge_iou)
        out.append(np.c_[kept, score[idx], cls[idx]].astype(np.float32))
    return out


def merge_boxes(
    kept: np.ndarray, kept_cls: np.ndarray, cand: np.ndarray, score: np.ndarray, cls: np.ndarray, min_iou: float
) -> np.ndarray:
    """Each kept xyxy box as the score-weighted mean of the candidates of its class at IoU > min_iou with it.
    Why: NMS keeps the single highest-scoring candidate and throws away its neighbours, which are further
    measurements of the same box; their mean is a tighter box (detector HISTORY.md, twenty-sixth session)."""
    w = (box_iou(kept, cand) > min_iou) * (kept_cls[:, None] == cls[None, :]) * score[None, :]
    total = w.sum(1, keepdims=True)
    return np.where(total > 0, (w @ cand) / np.maximum(total, 1e-12), kept)


def mirror_pred(pred: np.ndarray, size: int) -> np.ndarray:
    """Decoded predictions (B, N, 5+nc) on left-right mirrored inputs of width `size`, mapped back onto the
    unmirrored input (centre x -> size - x)."""
    out = pred.copy()
    out[..., 0] = size - out[..., 0]
    return out


class Detector:
    """Grayscale frames in, boxes in source pixels out. `backend`: auto (ONNX when the file exists), onnx, torch.
    `refine`: a second pass on a full-resolution crop around each confident box (refine.py); None turns it off."""

    def __init__(
        self,
        weights: str | Path | None = None,
        backend: str = "auto",
        threads: int = 2,
        imgsz: int | None = None,
        conf: float = 0.25,
        iou: float = 0.45,
        max_det: int = 300,
        spin_wait: bool = True,
        refine: RefineConfig | None = DEFAULT_REFINE,
        split: SplitConfig | None = DEFAULT_SPLIT,
        tta: bool = False,
        merge_iou: float = 0.0,
    ) -> None:
        self.conf, self.iou, self.max_det = conf, iou, max_det
        # `tta`: the first pass also on the mirrored frame, both views' candidates pooled into one NMS (twice the
        # network time); `merge_iou`: merge-NMS (nms_postprocess). Detector card, twenty-sixth session.
        self.tta, self.merge_iou = tta, merge_iou
        self.split = split  # merged boxes of two overlapping UGVs split in two (split.py); None: plain NMS
        self.refine = refine  # the second pass on full-resolution crops (refine.py); None: first pass only
        self.spin_wait = spin_wait
        weights = Path(weights) if weights else None
        if backend == "auto":
            backend = "onnx" if (weights is None or weights.suffix == ".onnx") else "torch"
        self.backend = backend
        self.threads = threads
        if backend == "onnx":
            self._init_onnx(weights or DEFAULT_ONNX, imgsz)
        else:
            self._init_torch(weights or DEFAULT_CKPT, imgsz)

    def _init_onnx(self, path: Path, imgsz: int | None) -> None:
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = self.threads
        so.inter_op_num_threads = 1
        if not self.spin_wait:
            so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        so.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
        providers = ["CPUExecutionProvider"]
        if "CUDAExecutionProvider" in ort.get_available_providers():
            providers.insert(0, "CUDAExecutionProvider")
        self.session = ort.InferenceSession(str(path), so, providers=providers)
        meta = json.loads(self.session.get_modelmeta().custom_metadata_map.get("uavugv", "{}"))
        self.imgsz = imgsz or int(meta.get("imgsz", 320))
        self.names = tuple(meta.get("names", ("ugv",)))
        self.weights = path

    def _init_torch(self, path: Path, imgsz: int | None) -> None:
        self.model, ckpt = load_checkpoint(path)
        self.imgsz = imgsz or checkpoint_imgsz(ckpt)
        self.names = self.model.cfg.names
        self.weights = path

    def forward(self, batch: np.ndarray) -> np.ndarray:
        """batch (B, 1, S, S) float32 in [0, 1] -> (B, N, 5+nc)."""
        if self.backend == "onnx":
            return np.asarray(self.session.run(None, {"images": batch})[0])
        with torch.inference_mode():
            out = self.model(torch.from_numpy(batch))
        assert isinstance(out, torch.Tensor)
        return out.numpy()

    def preprocess(self, imgs: list[np.ndarray]) -> tuple[np.ndarray, list[tuple[float, tuple[int, int]]]]:
        lbs, geo = [], []
        for img in imgs:  # grayscale already: __call__ converts once, for both passes
            lb, r, pad = letterbox(img, self.imgsz)
            lbs.append(lb)
            geo.append((r, pad))
        batch = np.stack(lbs)[:, None].astype(np.float32) / 255.0  # (B, 1, S, S)
        return batch, geo

    def __call__(self, imgs: list[np.ndarray]) -> list[np.ndarray]:
        """Detect in a list of grayscale (H, W) uint8 frames -> per frame (n, 6) x1 y1 x2 y2 score class, px."""
        if not imgs:
            return []
        imgs = [cv2.cvtColor(im, cv2.COLOR_BGR2GRAY) if im.ndim == 3 else im for im in imgs]
        batch, geo = self.preprocess(imgs)
        if self.tta:  # one network call for both views; the mirror's candidates join the frame's
            raw = self.forward(np.ascontiguousarray(np.concatenate([batch, batch[..., ::-1]])))
            pred = np.concatenate([raw[: len(imgs)], mirror_pred(raw[len(imgs) :], batch.shape[-1])], axis=1)
        else:
            pred = self.forward(batch)
        dets = nms_postprocess(pred, self.conf, self.iou, self.max_det, split=self.split, merge_iou=self.merge_iou)
        out = []
        for d, (r, (px, py)), img in zip(dets, geo, imgs, strict=True):
            d = d.copy()
            d[:, [0, 2]] = ((d[:, [0, 2]] - px) / r).clip(0, img.shape[1])
            d[:, [1, 3]] = ((d[:, [1, 3]] - py) / r).clip(0, img.shape[0])
            out.append(d)
        if self.refine is not None:
            out = refine(imgs, out, self._crop_boxes, self.refine, [g[0] for g in geo])
        return out

    def _crop_boxes(self, batch: np.ndarray) -> list[np.ndarray]:
        # A crop holds one UGV and maybe a neighbour's edge: a low threshold so a faint view still counts.
        return nms_postprocess(self.forward(batch), 0.05, 0.6, 20)
