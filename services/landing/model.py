"""PadNet: a small CNN that says whether the landing pad is in the C2 frame, where its centre is and how big it is.

Outputs per frame: a visibility logit, the pad centre offset (x right, y down, normalised to [-1, 1] from the image
centre, tanh) and the apparent size (pad width over image width, sigmoid). The spatial map is flattened, not
pooled, so position survives to the head. Preprocessing (resize to `input` square, x1/255) lives in the config.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class PadNetConfig:
    input: int = 96
    channels: tuple[int, ...] = (16, 32, 48, 64)
    hidden: int = 64
    dropout: float = 0.1

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, object]) -> PadNetConfig:
        channels = d["channels"]
        assert isinstance(channels, list | tuple)
        return PadNetConfig(
            input=int(str(d["input"])),
            channels=tuple(int(c) for c in channels),
            hidden=int(str(d["hidden"])),
            dropout=float(str(d["dropout"])),
        )


PRESETS: dict[str, PadNetConfig] = {
    "padnet": PadNetConfig(),
    "tiny": PadNetConfig(input=32, channels=(4, 8), hidden=8, dropout=0.0),
}


class ConvBN(nn.Module):
    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, 3, stride=stride, padding=1, bias=False)
        self.bn = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x)))


class PadNet(nn.Module):
    def __init__(self, cfg: PadNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        layers: list[nn.Module] = []
        cin = 1
        for c in cfg.channels:  # each stage: a stride-2 conv then a stride-1 conv
            layers += [ConvBN(cin, c, 2), ConvBN(c, c, 1)]
            cin = c
        self.features = nn.Sequential(*layers)
        side = cfg.input
        for _ in cfg.channels:
            side = (side + 1) // 2
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Dropout(cfg.dropout),
            nn.Linear(cin * side * side, cfg.hidden),
            nn.ReLU(),
            nn.Linear(cfg.hidden, 4),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x: (B, 1, input, input) in [0, 1] -> (B, 4): visibility logit, offset x, offset y (tanh), size (sigmoid)."""
        y = self.head(self.features(x))  # (B, 4) raw
        return torch.cat([y[:, :1], torch.tanh(y[:, 1:3]), torch.sigmoid(y[:, 3:4])], dim=1)


def preprocess(gray: np.ndarray, cfg: PadNetConfig) -> np.ndarray:
    """(H, W) uint8 -> (input, input) float32 in [0, 1]."""
    img = cv2.resize(gray, (cfg.input, cfg.input), interpolation=cv2.INTER_AREA)
    return img.astype(np.float32) * (1.0 / 255.0)


def n_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
