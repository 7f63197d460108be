"""YOLOv5's loss: CIoU box regression, objectness BCE against the (detached) IoU, class BCE only when nc > 1.

Targets follow upstream's assignment: a target goes to every anchor whose width/height ratio to it is below
`anchor_t` (4.0), in its own grid cell and the two neighbouring cells nearest its centre (offset 0.5), which
triples the positives and lets the 2*sigmoid-0.5 xy parameterisation reach [-0.5, 1.5].

With `unique`, an anchor in a cell serves one target only: the one whose centre is nearest the cell's centre.
Upstream lets two overlapping UGVs share a (cell, anchor) through the neighbour offsets; that prediction is then
regressed to both boxes at once and learns the box between them, which is how a pair becomes one detection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from services.detector.model import YOLO


@dataclass
class LossConfig:
    box: float = 0.05
    obj: float = 1.0
    cls: float = 0.5
    anchor_t: float = 4.0
    balance: tuple[float, float, float] = (4.0, 1.0, 0.4)  # objectness weight per level P3, P4, P5
    unique: bool = False  # one target per (image, anchor, cell): the nearest centre


def bbox_ciou(b1: torch.Tensor, b2: torch.Tensor, eps: float = 1e-7) -> torch.Tensor:
    """Complete IoU of paired boxes (N, 4) given as cx, cy, w, h."""
    (x1, y1, w1, h1), (x2, y2, w2, h2) = b1.unbind(-1), b2.unbind(-1)
    b1x1, b1x2, b1y1, b1y2 = x1 - w1 / 2, x1 + w1 / 2, y1 - h1 / 2, y1 + h1 / 2
    b2x1, b2x2, b2y1, b2y2 = x2 - w2 / 2, x2 + w2 / 2, y2 - h2 / 2, y2 + h2 / 2
    inter = (torch.min(b1x2, b2x2) - torch.max(b1x1, b2x1)).clamp(0) * (
        torch.min(b1y2, b2y2) - torch.max(b1y1, b2y1)
    ).clamp(0)
    union = w1 * h1 + w2 * h2 - inter + eps
    iou = inter / union
    cw = torch.max(b1x2, b2x2) - torch.min(b1x1, b2x1)  # enclosing box
    ch = torch.max(b1y2, b2y2) - torch.min(b1y1, b2y1)
    c2 = cw**2 + ch**2 + eps
    rho2 = (x2 - x1) ** 2 + (y2 - y1) ** 2
    v = (4 / math.pi**2) * (torch.atan(w2 / (h2 + eps)) - torch.atan(w1 / (h1 + eps))).pow(2)
    with torch.no_grad():
        alpha = v / (v - iou + (1 + eps))
    return iou - (rho2 / c2 + v * alpha)


class YoloLoss:
    def __init__(self, model: YOLO, cfg: LossConfig | None = None, imgsz: int = 640) -> None:
        self.cfg = cfg or LossConfig()
        det = model.detect
        self.nc, self.na, self.nl = det.nc, det.na, det.nl
        self.anchors: torch.Tensor = det.anchors  # (nl, na, 2) grid units
        # Upstream's scaling of the gains with the number of levels, classes and image size.
        k = 3 / self.nl
        self.w_box = self.cfg.box * k
        self.w_cls = self.cfg.cls * self.nc / 80 * k
        self.w_obj = self.cfg.obj * (imgsz / 640) ** 2 * k
        self.bce = nn.BCEWithLogitsLoss()

    def __call__(self, preds: list[torch.Tensor], targets: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """preds: per level (B, na, H, W, 5+nc); targets: (T, 6) = image index, class, cx, cy, w, h normalised.
        Returns the total (scaled by batch size, as upstream) and the detached (box, obj, cls) parts."""
        dev = preds[0].device
        lbox, lobj, lcls = (torch.zeros((), device=dev) for _ in range(3))
        for i, p in enumerate(preds):
            b, a, gj, gi, tbox, tcls, anch = self._build(p, targets, i)
            tobj = torch.zeros(p.shape[:4], dtype=p.dtype, device=dev)  # (B, na, H, W)
            if b.numel():
                ps = p[b, a, gj, gi]  # (n, 5+nc)
                pxy = ps[:, :2].sigmoid() * 2 - 0.5
                pwh = (ps[:, 2:4].sigmoid() * 2) ** 2 * anch
                iou = bbox_ciou(torch.cat((pxy, pwh), 1), tbox)
                lbox = lbox + (1.0 - iou).mean()
                # Where several targets share a cell, the highest IoU is written last and wins.
                iou = iou.detach().clamp(0).to(tobj.dtype)
                order = iou.argsort()
                tobj[b[order], a[order], gj[order], gi[order]] = iou[order]
                if self.nc > 1:
                    t = torch.zeros_like(ps[:, 5:])
                    t[torch.arange(len(tcls)), tcls] = 1.0
                    lcls = lcls + self.bce(ps[:, 5:], t)
            lobj = lobj + self.bce(p[..., 4], tobj) * self.cfg.balance[i]
        lbox, lobj, lcls = lbox * self.w_box, lobj * self.w_obj, lcls * self.w_cls
        bs = preds[0].shape[0]
        return (lbox + lobj + lcls) * bs, torch.stack((lbox, lobj, lcls)).detach()

    def _build(self, p: torch.Tensor, targets: torch.Tensor, i: int) -> tuple[torch.Tensor, ...]:
        """Match targets to anchors and cells on level i (upstream's build_targets, one level at a time)."""
        ny, nx = p.shape[2], p.shape[3]
        anchors = self.anchors[i].to(p.device)  # (na, 2)
        nt = targets.shape[0]
        gain = torch.tensor([1, 1, nx, ny, nx, ny], dtype=targets.dtype, device=p.device)
        t = targets * gain  # (T, 6) in grid units
        ai = torch.arange(self.na, device=p.device).view(-1, 1).repeat(1, nt)  # (na, T)
        t = torch.cat((t.repeat(self.na, 1, 1), ai[..., None].to(t.dtype)), 2)  # (na, T, 7)
        if nt:
            r = t[..., 4:6] / anchors[:, None]  # (na, T, 2)
            t = t[torch.max(r, 1 / r).max(2)[0] < self.cfg.anchor_t]  # (m, 7)
            g = 0.5
            gxy = t[:, 2:4]
            gxi = gain[[2, 3]] - gxy
            j, k = ((gxy % 1 < g) & (gxy > 1)).T
            l_, m = ((gxi % 1 < g) & (gxi > 1)).T
            sel = torch.stack((torch.ones_like(j), j, k, l_, m))  # (5, m)
            off = torch.tensor([[0, 0], [1, 0], [0, 1], [-1, 0], [0, -1]], device=p.device, dtype=t.dtype) * g
            offsets = (torch.zeros_like(gxy)[None] + off[:, None])[sel]
            t = t.repeat((5, 1, 1))[sel]
        else:
            t = t[0]
            offsets = torch.zeros((0, 2), device=p.device)
        b, c = t[:, 0].long(), t[:, 1].long()
        gxy, gwh, a = t[:, 2:4], t[:, 4:6], t[:, 6].long()
        gij = (gxy - offsets).long()
        gi, gj = gij[:, 0].clamp(0, nx - 1), gij[:, 1].clamp(0, ny - 1)
        tbox = torch.cat((gxy - torch.stack((gi, gj), 1), gwh), 1)
        if self.cfg.unique and len(b) > 1:
            keep = nearest_per_slot(((b * self.na + a) * ny + gj) * nx + gi, (tbox[:, :2] - 0.5).pow(2).sum(1))
            b, a, gj, gi, tbox, c = b[keep], a[keep], gj[keep], gi[keep], tbox[keep], c[keep]
        return b, a, gj, gi, tbox, c, anchors[a]


def nearest_per_slot(slot: torch.Tensor, dist: torch.Tensor) -> torch.Tensor:
    """Indices keeping, for each distinct slot id, the entry with the smallest dist (ties: the first)."""
    by_dist = torch.argsort(dist, stable=True)
    by_slot = by_dist[torch.argsort(slot[by_dist], stable=True)]
    s = slot[by_slot]
    first = torch.ones_like(s, dtype=torch.bool)
    first[1:] = s[1:] != s[:-1]
    return by_slot[first]
