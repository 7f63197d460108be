"""YOLOv5 (v7.0 layout) in plain PyTorch, built from one config dataclass instead of an evaluated YAML.

Blocks keep upstream's names (Conv, Bottleneck, C3, SPPF, Detect) and the backbone/neck wiring of
yolov5{n,s}.yaml, so depth/width multiples give the same layer shapes; the input has one (grayscale) channel.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import torch
from torch import nn

ANCHORS: tuple[tuple[float, ...], ...] = (
    (10, 13, 16, 30, 33, 23),  # P3/8
    (30, 61, 62, 45, 59, 119),  # P4/16
    (116, 90, 156, 198, 373, 326),  # P5/32
)
STRIDES = (8, 16, 32)


@dataclass
class ModelConfig:
    depth_multiple: float = 0.33
    width_multiple: float = 0.25
    nc: int = 1
    in_channels: int = 1
    anchors: tuple[tuple[float, ...], ...] = field(default_factory=lambda: ANCHORS)
    names: tuple[str, ...] = ("ugv",)

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> ModelConfig:
        d = dict(d)
        d["anchors"] = tuple(tuple(a) for a in d["anchors"])  # type: ignore[attr-defined]
        d["names"] = tuple(d["names"])  # type: ignore[arg-type]
        return cls(**d)  # type: ignore[arg-type]


SCALES = {"n": (0.33, 0.25), "s": (0.33, 0.50), "tiny": (0.33, 0.0625)}


def config_for(scale: str, nc: int = 1, names: tuple[str, ...] | None = None) -> ModelConfig:
    depth, width = SCALES[scale]
    default = ("ugv",) if nc == 1 else tuple(f"class{i}" for i in range(nc))
    return ModelConfig(depth, width, nc=nc, names=names or default)


def _ch(c: int, width: float) -> int:
    return int(math.ceil(c * width / 8) * 8)  # upstream's make_divisible(c * gw, 8)


def _n(n: int, depth: float) -> int:
    return max(round(n * depth), 1)


class Conv(nn.Module):
    """Conv2d (no bias) -> BatchNorm -> SiLU, 'same' padding."""

    def __init__(self, c1: int, c2: int, k: int = 1, s: int = 1, p: int | None = None) -> None:
        super().__init__()
        self.conv = nn.Conv2d(c1, c2, k, s, k // 2 if p is None else p, bias=False)
        self.bn = nn.BatchNorm2d(c2, eps=1e-3, momentum=0.03)
        self.act = nn.SiLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class Bottleneck(nn.Module):
    def __init__(self, c1: int, c2: int, shortcut: bool = True, e: float = 0.5) -> None:
        super().__init__()
        c_ = int(c2 * e)
        self.cv1 = Conv(c1, c_, 1)
        self.cv2 = Conv(c_, c2, 3)
        self.add = shortcut and c1 == c2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.cv2(self.cv1(x))
        return x + y if self.add else y


class C3(nn.Module):
    """CSP bottleneck with 3 convolutions: two 1x1 branches, n bottlenecks on one, concat, 1x1."""

    def __init__(self, c1: int, c2: int, n: int = 1, shortcut: bool = True) -> None:
        super().__init__()
        c_ = c2 // 2
        self.cv1 = Conv(c1, c_, 1)
        self.cv2 = Conv(c1, c_, 1)
        self.cv3 = Conv(2 * c_, c2, 1)
        self.m = nn.Sequential(*(Bottleneck(c_, c_, shortcut, e=1.0) for _ in range(n)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.cv3(torch.cat((self.m(self.cv1(x)), self.cv2(x)), 1))


class SPPF(nn.Module):
    """Spatial pyramid pooling, fast: three chained 5x5 max-pools equal SPP's 5/9/13 kernels."""

    def __init__(self, c1: int, c2: int, k: int = 5) -> None:
        super().__init__()
        c_ = c1 // 2
        self.cv1 = Conv(c1, c_, 1)
        self.cv2 = Conv(c_ * 4, c2, 1)
        self.m = nn.MaxPool2d(k, 1, k // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.cv1(x)
        y1 = self.m(x)
        y2 = self.m(y1)
        return self.cv2(torch.cat((x, y1, y2, self.m(y2)), 1))


class Detect(nn.Module):
    """One 1x1 conv per level to na*(5+nc) channels. Training returns raw maps (B, na, H, W, 5+nc); inference
    returns decoded boxes (B, N, 5+nc) with xywh in input pixels and sigmoid scores."""

    def __init__(self, nc: int, anchors: tuple[tuple[float, ...], ...], ch: tuple[int, ...]) -> None:
        super().__init__()
        self.nc, self.no = nc, nc + 5
        self.nl, self.na = len(anchors), len(anchors[0]) // 2
        self.register_buffer("stride", torch.tensor(STRIDES, dtype=torch.float32))
        a = torch.tensor(anchors, dtype=torch.float32).view(self.nl, self.na, 2)
        self.register_buffer("anchors", a / self.stride.view(-1, 1, 1))  # in grid units, what the loss uses
        self.m = nn.ModuleList(nn.Conv2d(c, self.no * self.na, 1) for c in ch)
        self._init_biases()

    def _init_biases(self) -> None:
        # Upstream's prior: ~8 objects per 640 image for objectness, 0.6 / nc for classes.
        for conv, s in zip(self.m, STRIDES, strict=True):
            b = conv.bias.view(self.na, -1)
            with torch.no_grad():
                b[:, 4] += math.log(8 / (640 / s) ** 2)
                b[:, 5:] += math.log(0.6 / (self.nc - 0.99)) if self.nc > 1 else 0.0

    def forward(self, xs: list[torch.Tensor]) -> list[torch.Tensor] | torch.Tensor:
        out = []
        for i, x in enumerate(xs):
            bs, _, ny, nx = x.shape
            out.append(self.m[i](x).view(bs, self.na, self.no, ny, nx).permute(0, 1, 3, 4, 2).contiguous())
        if self.training:
            return out
        return torch.cat([self._decode(p, i) for i, p in enumerate(out)], 1)

    def _decode(self, p: torch.Tensor, i: int) -> torch.Tensor:
        bs, na, ny, nx, no = p.shape
        yv, xv = torch.meshgrid(torch.arange(ny, dtype=p.dtype), torch.arange(nx, dtype=p.dtype), indexing="ij")
        grid = torch.stack((xv, yv), 2).view(1, 1, ny, nx, 2) - 0.5
        anchor = (self.anchors[i] * self.stride[i]).view(1, na, 1, 1, 2)
        y = p.sigmoid()
        xy = (y[..., :2] * 2 + grid) * self.stride[i]  # (B, na, ny, nx, 2) pixels
        wh = (y[..., 2:4] * 2) ** 2 * anchor
        return torch.cat((xy, wh, y[..., 4:]), -1).view(bs, -1, no)


class YOLO(nn.Module):
    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        c = [_ch(x, cfg.width_multiple) for x in (64, 128, 256, 512, 1024)]
        n3, n6, n9 = (_n(k, cfg.depth_multiple) for k in (3, 6, 9))
        # backbone
        self.b0 = Conv(cfg.in_channels, c[0], 6, 2, 2)  # P1/2
        self.b1 = nn.Sequential(Conv(c[0], c[1], 3, 2), C3(c[1], c[1], n3))  # P2/4
        self.b2 = nn.Sequential(Conv(c[1], c[2], 3, 2), C3(c[2], c[2], n6))  # P3/8
        self.b3 = nn.Sequential(Conv(c[2], c[3], 3, 2), C3(c[3], c[3], n9))  # P4/16
        self.b4 = nn.Sequential(Conv(c[3], c[4], 3, 2), C3(c[4], c[4], n3), SPPF(c[4], c[4], 5))  # P5/32
        # PANet neck: top-down then bottom-up
        self.h10 = Conv(c[4], c[3], 1)
        self.h13 = C3(c[3] * 2, c[3], n3, shortcut=False)
        self.h14 = Conv(c[3], c[2], 1)
        self.h17 = C3(c[2] * 2, c[2], n3, shortcut=False)  # P3 out
        self.h18 = Conv(c[2], c[2], 3, 2)
        self.h20 = C3(c[2] * 2, c[3], n3, shortcut=False)  # P4 out
        self.h21 = Conv(c[3], c[3], 3, 2)
        self.h23 = C3(c[3] * 2, c[4], n3, shortcut=False)  # P5 out
        self.up = nn.Upsample(scale_factor=2, mode="nearest")
        self.detect = Detect(cfg.nc, cfg.anchors, (c[2], c[3], c[4]))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor] | torch.Tensor:
        # x: (B, 1, H, W) in [0, 1], H and W multiples of 32
        p2 = self.b1(self.b0(x))  # (B, c1, H/4, W/4)
        p3 = self.b2(p2)  # (B, c2, H/8, W/8)
        p4 = self.b3(p3)  # (B, c3, H/16, W/16)
        p5 = self.b4(p4)  # (B, c4, H/32, W/32)
        h10 = self.h10(p5)  # (B, c3, H/32, W/32)
        h13 = self.h13(torch.cat((self.up(h10), p4), 1))  # (B, c3, H/16, W/16)
        h14 = self.h14(h13)  # (B, c2, H/16, W/16)
        o3 = self.h17(torch.cat((self.up(h14), p3), 1))  # (B, c2, H/8, W/8)
        o4 = self.h20(torch.cat((self.h18(o3), h14), 1))  # (B, c3, H/16, W/16)
        o5 = self.h23(torch.cat((self.h21(o4), h10), 1))  # (B, c4, H/32, W/32)
        return self.detect([o3, o4, o5])


def count_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
