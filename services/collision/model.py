"""DroNet (Loquercio et al. 2018): ResNet-8 on a 200x200 grayscale crop, with a steering and a collision head.

Preprocessing is part of the model's config so a checkpoint alone rebuilds inference: the frame is resized to
320x240, a 200x200 crop is taken centred horizontally and from the bottom (the ground ahead, where obstacles are),
and scaled by 1/255. Padding reproduces Keras "same" convolutions and a "valid" max-pool, so the feature map ends
at 7x7x128 exactly as in the paper. Steering follows REP-103: positive steers left.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn


@dataclass(frozen=True)
class DroNetConfig:
    resize_wh: tuple[int, int] = (320, 240)
    crop: int = 200
    stem: int = 32  # 5x5 stride-2 stem conv
    channels: tuple[int, int, int] = (32, 64, 128)
    dropout: float = 0.5

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @staticmethod
    def from_dict(d: dict[str, object]) -> DroNetConfig:
        wh, ch = d["resize_wh"], d["channels"]
        assert isinstance(wh, list | tuple) and isinstance(ch, list | tuple)
        return DroNetConfig(
            resize_wh=(int(wh[0]), int(wh[1])),
            crop=int(str(d["crop"])),
            stem=int(str(d["stem"])),
            channels=(int(ch[0]), int(ch[1]), int(ch[2])),
            dropout=float(str(d["dropout"])),
        )


PRESETS: dict[str, DroNetConfig] = {
    "dronet": DroNetConfig(),
    # For tests: same topology, a fraction of the width and a 48x48 crop; trains in a second.
    "tiny": DroNetConfig(resize_wh=(64, 48), crop=40, stem=4, channels=(4, 8, 8), dropout=0.5),
}


def feature_side(cfg: DroNetConfig) -> int:
    s = (cfg.crop + 2 * 2 - 5) // 2 + 1  # stem conv 5x5 s2, pad 2
    s = (s - 3) // 2 + 1  # max-pool 3x3 s2, no pad
    for _ in cfg.channels:
        s = (s + 2 - 3) // 2 + 1  # conv 3x3 s2, pad 1
    return s


class ResBlock(nn.Module):
    """BN-ReLU-conv3x3/s2, BN-ReLU-conv3x3/s1, plus a 1x1/s2 projection of the block input."""

    def __init__(self, cin: int, cout: int) -> None:
        super().__init__()
        self.bn1 = nn.BatchNorm2d(cin)
        self.conv1 = nn.Conv2d(cin, cout, 3, stride=2, padding=1)
        self.bn2 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, stride=1, padding=1)
        self.shortcut = nn.Conv2d(cin, cout, 1, stride=2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.conv1(F.relu(self.bn1(x)))  # (B, cout, ceil(H/2), ceil(W/2))
        y = self.conv2(F.relu(self.bn2(y)))  # (B, cout, ceil(H/2), ceil(W/2))
        return y + self.shortcut(x)


class DroNet(nn.Module):
    def __init__(self, cfg: DroNetConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.stem = nn.Conv2d(1, cfg.stem, 5, stride=2, padding=2)
        self.pool = nn.MaxPool2d(3, stride=2)
        cins = (cfg.stem, *cfg.channels[:-1])
        self.blocks = nn.Sequential(*[ResBlock(a, b) for a, b in zip(cins, cfg.channels, strict=True)])
        self.dropout = nn.Dropout(cfg.dropout)
        n = cfg.channels[-1] * feature_side(cfg) ** 2
        self.steer = nn.Linear(n, 1)
        self.coll = nn.Linear(n, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x: (B, 1, crop, crop) in [0, 1] -> steering (B,), collision logit (B,)."""
        x = self.pool(self.stem(x))  # (B, stem, 49, 49) for the full model
        x = self.blocks(x)  # (B, 128, 7, 7)
        x = self.dropout(F.relu(torch.flatten(x, 1)))  # (B, 6272)
        return self.steer(x).squeeze(1), self.coll(x).squeeze(1)


def preprocess(gray: np.ndarray, cfg: DroNetConfig) -> np.ndarray:
    """(H, W) uint8 frame of any size -> (crop, crop) float32 in [0, 1]: resize, bottom-centre crop."""
    w, h = cfg.resize_wh
    img = cv2.resize(gray, (w, h), interpolation=cv2.INTER_AREA)
    x0 = (w - cfg.crop) // 2
    y0 = h - cfg.crop
    return img[y0 : y0 + cfg.crop, x0 : x0 + cfg.crop].astype(np.float32) * (1.0 / 255.0)


def n_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
