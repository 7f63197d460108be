"""The heading network: the paper's MLP (4 -> 64 -> 32 -> 1, ReLU), trained as K independent members at once.

Members share nothing but the tensors they are stored in: weights are (K, in, out), the loss is the sum of the
members' own mean losses, and Adam is element-wise, so K members train exactly as K separate runs would (each
with its own seed for init and batch order) at the cost of one. K=1 is the paper's model; K=100 is the seed
study in seconds; a small K is an ensemble whose spread is a per-prediction uncertainty.

Checkpoints are JSON (weights, model and training config, feature normaliser, metrics): readable, no pickle,
and inference needs numpy only (`Predictor`).
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from services.heading.features import BASELINE_FEATURE, FEATURE_SETS, Normaliser

FORMAT = "uavugv-heading/1"


@dataclass
class ModelConfig:
    features: str = "paper"
    hidden: tuple[int, ...] = (64, 32)
    standardise: bool = False
    residual: bool = False  # predict the correction to the geometric baseline (feature `bearing_g`)

    @property
    def n_in(self) -> int:
        return len(FEATURE_SETS[self.features])

    def offset_deg(self, features: np.ndarray) -> np.ndarray:
        """What the network's output is added to: the baseline bearing for residual models, else 0."""
        if not self.residual:
            return np.zeros(len(features))
        return 10.0 * np.asarray(features, np.float64)[:, FEATURE_SETS[self.features].index(BASELINE_FEATURE)]


@dataclass
class TrainConfig:
    epochs: int = 100
    lr: float = 1e-3
    batch: int = 32
    schedule: str = "constant"  # or "cosine": lr decays to 0 over the run
    seed: int = 0
    boxes: str = "truth"


@dataclass
class Preset:
    model: ModelConfig
    train: TrainConfig = field(default_factory=TrainConfig)
    note: str = ""


PRESETS: dict[str, Preset] = {
    "paper": Preset(ModelConfig(), note="the paper: 4 features, 64-32, MSE, Adam 1e-3, batch 32, 100 epochs"),
    "paper-std": Preset(ModelConfig(standardise=True), note="paper + standardised inputs and target"),
    "box": Preset(ModelConfig("box", (64, 32), True), note="10 box features, standardised"),
    "wide": Preset(
        ModelConfig("box", (128, 128, 64), True),
        TrainConfig(epochs=200, schedule="cosine"),
        note="10 box features, 128-128-64, 200 epochs, cosine lr",
    ),
    "geo": Preset(
        ModelConfig("geo", (128, 128, 64), True),
        TrainConfig(epochs=200, schedule="cosine"),
        note="box + calibrated bearings, 128-128-64, 200 epochs, cosine lr",
    ),
    "geo-res": Preset(
        ModelConfig("geo", (128, 128, 64), True, residual=True),
        TrainConfig(epochs=200, schedule="cosine"),
        note="geo features, predicts the correction to the geometric baseline, 128-128-64, 200 epochs, cosine lr",
    ),
    "tiny": Preset(ModelConfig("paper", (16,), True), TrainConfig(epochs=5), note="tests"),
}


def build_members(cfg: ModelConfig, seeds: list[int]) -> list[Any]:
    """Per-layer (K, in, out) weights and (K, 1, out) biases, each member drawn from its own seed the way
    torch.nn.Linear initialises (uniform in +-1/sqrt(fan_in))."""
    import torch

    dims = [cfg.n_in, *cfg.hidden, 1]
    gens = [torch.Generator().manual_seed(int(s)) for s in seeds]
    params = []
    for fan_in, fan_out in zip(dims[:-1], dims[1:], strict=True):
        bound = 1 / math.sqrt(fan_in)
        w = torch.stack([(torch.rand(fan_in, fan_out, generator=g) * 2 - 1) * bound for g in gens])
        b = torch.stack([(torch.rand(1, fan_out, generator=g) * 2 - 1) * bound for g in gens])
        params += [w.requires_grad_(), b.requires_grad_()]
    return params


def forward(params: list[Any], x: Any) -> Any:
    """x (K, B, F) -> (K, B): every member on its own batch."""
    import torch

    h = x
    n_layers = len(params) // 2
    for i in range(n_layers):
        h = torch.baddbmm(params[2 * i + 1], h, params[2 * i])  # (K, B, out)
        if i < n_layers - 1:
            h = torch.relu(h)
    return h.squeeze(-1)


class Predictor:
    """Numpy inference of a checkpoint: features in, degrees out (mean over members, and their spread)."""

    def __init__(
        self,
        layers: list[tuple[np.ndarray, np.ndarray]],
        normaliser: Normaliser,
        model: ModelConfig,
        train: TrainConfig | None = None,
        metrics: dict[str, Any] | None = None,
    ) -> None:
        self.layers = layers  # [(W (K, in, out), b (K, 1, out)), ...]
        self.normaliser = normaliser
        self.model = model
        self.train = train or TrainConfig()
        self.metrics = metrics or {}

    @property
    def members(self) -> int:
        return int(self.layers[0][0].shape[0])

    def predict_members(self, features: np.ndarray) -> np.ndarray:
        """(N, F) -> (K, N) degrees."""
        h = self.normaliser.x(np.asarray(features, np.float32))[None]  # (1, N, F)
        for i, (w, b) in enumerate(self.layers):
            h = h @ w + b  # (K, N, out)
            if i < len(self.layers) - 1:
                h = np.maximum(h, 0.0)
        out = np.asarray(self.normaliser.y_inverse(h[..., 0]), dtype=np.float64)
        return np.asarray(out + self.model.offset_deg(features))

    def predict(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, F) -> mean (N,) and member standard deviation (N,) in degrees (zeros for one member)."""
        out = self.predict_members(features)
        return out.mean(axis=0), out.std(axis=0)

    def member(self, k: int) -> Predictor:
        return Predictor(
            [(w[k : k + 1], b[k : k + 1]) for w, b in self.layers],
            self.normaliser,
            self.model,
            self.train,
            self.metrics,
        )

    @classmethod
    def from_params(
        cls,
        params: list[Any],
        normaliser: Normaliser,
        model: ModelConfig,
        train: TrainConfig,
        metrics: dict[str, Any] | None = None,
    ) -> Predictor:
        arrays = [p.detach().cpu().numpy().astype(np.float32) for p in params]
        return cls(list(zip(arrays[0::2], arrays[1::2], strict=True)), normaliser, model, train, metrics)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        doc = {
            "format": FORMAT,
            "model": asdict(self.model),
            "train": asdict(self.train),
            "normaliser": self.normaliser.to_dict(),
            "metrics": self.metrics,
            # float32 round-trips exactly through 9 significant digits
            "layers": [
                {
                    "w": np.vectorize(lambda v: float(f"{v:.9g}"))(w).tolist(),
                    "b": np.vectorize(lambda v: float(f"{v:.9g}"))(b).tolist(),
                }
                for w, b in self.layers
            ],
        }
        path.write_text(json.dumps(doc, separators=(",", ":")))
        return path

    @classmethod
    def load(cls, path: str | Path) -> Predictor:
        doc = json.loads(Path(path).read_text())
        if doc.get("format") != FORMAT:
            raise ValueError(f"{path}: not a heading checkpoint (format {doc.get('format')!r})")
        model = ModelConfig(**{**doc["model"], "hidden": tuple(doc["model"]["hidden"])})
        layers = [(np.asarray(lay["w"], np.float32), np.asarray(lay["b"], np.float32)) for lay in doc["layers"]]
        return cls(
            layers, Normaliser.from_dict(doc["normaliser"]), model, TrainConfig(**doc["train"]), doc.get("metrics", {})
        )
