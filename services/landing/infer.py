"""The two pad detectors behind one interface: `estimate(gray) -> PadEstimate`.

`learned` is PadNet (ONNX Runtime when the .onnx export sits next to the checkpoint, else PyTorch); `classical` is
the contour + template detector. Which one the service uses by default was decided by measurement (MODEL_CARD.md).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch

from services.common.checkpoint import load_checkpoint
from services.landing.classical import ClassicalDetector
from services.landing.core import Estimate as PadEstimate
from services.landing.model import PadNet, PadNetConfig, preprocess

KIND = "landing"
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "padnet.pt"


def load_model(path: str | Path) -> PadNet:
    blob = load_checkpoint(path, KIND)
    model = PadNet(PadNetConfig.from_dict(blob["model_config"]))
    model.load_state_dict(blob["state_dict"])
    return model.eval()


def _clip(v: float, lo: float, hi: float) -> float:
    return float(min(hi, max(lo, v)))


class LearnedDetector:
    def __init__(self, checkpoint: str | Path, backend: str = "onnx", threads: int = 1, threshold: float = 0.5) -> None:
        checkpoint = Path(checkpoint)
        self.threshold = threshold
        blob = load_checkpoint(checkpoint, KIND)
        self.cfg = PadNetConfig.from_dict(blob["model_config"])
        self._session = None
        onnx_path = next(
            (p for p in (checkpoint.with_suffix(".onnx"), checkpoint.parent / "model.onnx") if p.is_file()), None
        )
        if backend == "onnx" and onnx_path is not None:
            import onnxruntime as ort

            so = ort.SessionOptions()
            so.intra_op_num_threads, so.inter_op_num_threads = threads, 1
            self._session = ort.InferenceSession(str(onnx_path), so, providers=["CPUExecutionProvider"])
        else:
            torch.set_num_threads(threads)
            self.model = load_model(checkpoint)

    def raw(self, gray: np.ndarray) -> np.ndarray:
        x = preprocess(gray, self.cfg)[None, None]  # (1, 1, input, input)
        if self._session is not None:
            return np.asarray(self._session.run(None, {"image": x})[0][0])
        with torch.no_grad():
            return self.model(torch.from_numpy(x))[0].numpy()

    def estimate(self, gray: np.ndarray) -> PadEstimate:
        logit, ox, oy, size = (float(v) for v in self.raw(gray))
        p = 1.0 / (1.0 + math.exp(-_clip(logit, -60.0, 60.0)))
        if p < self.threshold:
            return PadEstimate(False, p)
        return PadEstimate(True, p, _clip(ox, -1, 1), _clip(oy, -1, 1), _clip(size, 0, 1))


class ClassicalEstimator:
    def __init__(self, threshold: float = 0.5) -> None:
        self.detector = ClassicalDetector(threshold)

    def estimate(self, gray: np.ndarray) -> PadEstimate:
        d = self.detector.detect(gray)
        conf = _clip((d.score + 1.0) / 2.0, 0.0, 1.0)
        if not d.visible:
            return PadEstimate(False, conf)
        h, w = gray.shape
        return PadEstimate(
            True,
            conf,
            _clip((d.cx - w / 2) / (w / 2), -1, 1),
            _clip((d.cy - h / 2) / (h / 2), -1, 1),
            _clip(d.width_px / w, 0, 1),
        )


def make_estimator(
    method: str = "learned",
    weights: str | Path = DEFAULT_WEIGHTS,
    backend: str = "onnx",
    threads: int = 1,
    threshold: float | None = None,
) -> LearnedDetector | ClassicalEstimator:
    if method == "classical":
        return ClassicalEstimator(0.5 if threshold is None else threshold)
    return LearnedDetector(weights, backend, threads, 0.5 if threshold is None else threshold)
