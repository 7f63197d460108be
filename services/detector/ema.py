"""Exponential moving average of the weights, with YOLOv5's ramp: decay 0.9999 * (1 - exp(-updates / 2000)),
so early updates are taken almost whole. Buffers (BN statistics) are averaged the same way."""

from __future__ import annotations

import copy
import math

import torch
from torch import nn


class ModelEMA:
    def __init__(self, model: nn.Module, decay: float = 0.9999, tau: float = 2000.0) -> None:
        self.ema = copy.deepcopy(model).eval()
        for p in self.ema.parameters():
            p.requires_grad_(False)
        self.decay, self.tau, self.updates = decay, tau, 0

    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / self.tau))
        msd = model.state_dict()
        with torch.no_grad():
            for k, v in self.ema.state_dict().items():
                if v.dtype.is_floating_point:
                    v.mul_(d).add_(msd[k].detach(), alpha=1 - d)

    def load(self, state: dict[str, torch.Tensor], updates: int) -> None:
        self.ema.load_state_dict({k: v.float() if v.is_floating_point() else v for k, v in state.items()})
        self.updates = updates
