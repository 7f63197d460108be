"""Inference from a checkpoint or its ONNX export: one grayscale frame in, (steering, collision probability) out.

ONNX Runtime is the service default: measured ~2 ms per 200x200 frame on one core against ~10 ms for eager
PyTorch (see `uavugv bench collision`). Both run the same preprocessing from the checkpoint's config.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from services.collision.model import DroNet, DroNetConfig, preprocess
from services.common.checkpoint import load_checkpoint

KIND = "collision"
WEIGHTS_DIR = Path(__file__).resolve().parent / "weights"
DEFAULT_WEIGHTS = WEIGHTS_DIR / "dronet.pt"


def load_model(path: str | Path) -> DroNet:
    blob = load_checkpoint(path, KIND)
    model = DroNet(DroNetConfig.from_dict(blob["model_config"]))
    model.load_state_dict(blob["state_dict"])
    return model.eval()


def _sigmoid(x: float) -> float:
    return float(1.0 / (1.0 + np.exp(-np.clip(x, -60.0, 60.0))))


class TorchPredictor:
    def __init__(self, checkpoint: str | Path) -> None:
        self.model = load_model(checkpoint)
        self.cfg = self.model.cfg

    def predict(self, gray: np.ndarray) -> tuple[float, float]:
        x = torch.from_numpy(preprocess(gray, self.cfg))[None, None]  # (1, 1, crop, crop)
        with torch.no_grad():
            s, logit = self.model(x)
        return float(np.clip(s.item(), -1.0, 1.0)), _sigmoid(logit.item())


class OnnxPredictor:
    def __init__(self, onnx_path: str | Path, cfg: DroNetConfig, threads: int = 1) -> None:
        import onnxruntime as ort

        so = ort.SessionOptions()
        so.intra_op_num_threads = threads
        so.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(onnx_path), so, providers=["CPUExecutionProvider"])
        self.cfg = cfg

    def predict(self, gray: np.ndarray) -> tuple[float, float]:
        x = preprocess(gray, self.cfg)[None, None]  # (1, 1, crop, crop)
        s, logit = self.session.run(None, {"image": x})
        return float(np.clip(s[0], -1.0, 1.0)), _sigmoid(float(logit[0]))


def make_predictor(checkpoint: str | Path, backend: str = "onnx", threads: int = 1) -> TorchPredictor | OnnxPredictor:
    """`onnx` uses the .onnx next to the checkpoint (same stem or model.onnx) and falls back to torch without it."""
    checkpoint = Path(checkpoint)
    if backend == "onnx":
        for cand in (checkpoint.with_suffix(".onnx"), checkpoint.parent / "model.onnx"):
            if cand.is_file():
                cfg = DroNetConfig.from_dict(load_checkpoint(checkpoint, KIND)["model_config"])
                return OnnxPredictor(cand, cfg, threads)
    torch.set_num_threads(threads)
    return TorchPredictor(checkpoint)
