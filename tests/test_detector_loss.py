"""YOLOv5 loss: CIoU, upstream's target assignment, and the loss falls when overfitting a few images."""

from __future__ import annotations

from pathlib import Path

import torch
from detector_synth import make_dataset, one_torch_thread  # noqa: F401

from services.detector.data import AugmentConfig, YoloDataset, collate
from services.detector.loss import LossConfig, YoloLoss, bbox_ciou, nearest_per_slot
from services.detector.model import YOLO, config_for


def test_ciou() -> None:
    a = torch.tensor([[5.0, 5.0, 4.0, 2.0]])
    assert torch.allclose(bbox_ciou(a, a), torch.ones(1), atol=1e-6)
    far = torch.tensor([[50.0, 50.0, 4.0, 2.0]])
    assert float(bbox_ciou(a, far)) < 0  # no overlap: the centre-distance term makes it negative
    shifted = torch.tensor([[6.0, 5.0, 4.0, 2.0]])
    assert 0 < float(bbox_ciou(a, shifted)) < 1


def test_target_assignment_neighbours_and_anchor_ratio() -> None:
    model = YOLO(config_for("tiny"))
    loss = YoloLoss(model, imgsz=256)
    p = torch.zeros(1, 3, 32, 32, 6)  # level P3 of a 256 input
    # One target at grid (10.3, 20.7): its own cell plus the left (x frac < .5) and lower (y frac > .5) neighbours.
    t = torch.tensor([[0, 0, 10.3 / 32, 20.7 / 32, 2.0 / 32, 3.0 / 32]])
    b, a, gj, gi, tbox, tcls, anch = loss._build(p, t, 0)
    cells = {(int(j), int(i)) for j, i in zip(gj, gi, strict=True)}
    assert cells == {(20, 10), (20, 9), (21, 10)}
    # Every P3 anchor (1.25-4.1 cells) is within a ratio of 4 of a 2x3-cell box: 3 anchors x 3 cells.
    assert len(b) == 9 and set(a.tolist()) == {0, 1, 2}
    assert bool((tbox[:, :2] > -0.5).all() and (tbox[:, :2] < 1.5).all())
    huge = torch.tensor([[0, 0, 0.5, 0.5, 0.9, 0.9]])  # 29 cells: ratio > 4 to every P3 anchor
    assert len(loss._build(p, huge, 0)[0]) == 0


def test_loss_falls_overfitting_a_few_images(tmp_path: Path) -> None:
    data = make_dataset(tmp_path / "d", n_train=4, n_val=1, size=64)
    ds = YoloDataset(data, "train", 64, augment=False, aug=AugmentConfig())
    imgs, targets = collate([ds[i] for i in range(len(ds))])
    torch.manual_seed(0)
    model = YOLO(config_for("tiny")).train()
    loss_fn = YoloLoss(model, imgsz=64)
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    losses = []
    for _ in range(40):
        loss, parts = loss_fn(model(imgs.float() / 255.0), targets)  # type: ignore[arg-type]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.5 * losses[0]
    assert parts[2] == 0  # one class: no class loss


def test_unique_assignment_gives_a_shared_cell_to_the_nearest_target() -> None:
    model = YOLO(config_for("tiny"))
    p = torch.zeros(1, 3, 32, 32, 6)
    # Two same-size boxes half a width apart: upstream's neighbour offsets put both in cells (20, 10) and (20, 11).
    t = torch.tensor(
        [[0, 0, 10.8 / 32, 20.5 / 32, 2.0 / 32, 3.0 / 32], [0, 0, 11.3 / 32, 20.5 / 32, 2.0 / 32, 3.0 / 32]]
    )
    shared = YoloLoss(model, imgsz=256)._build(p, t, 0)
    slots = [(int(a), int(j), int(i)) for a, j, i in zip(shared[1], shared[2], shared[3], strict=True)]
    assert len(slots) > len(set(slots))
    unique = YoloLoss(model, LossConfig(unique=True), imgsz=256)._build(p, t, 0)
    kept = [(int(a), int(j), int(i)) for a, j, i in zip(unique[1], unique[2], unique[3], strict=True)]
    assert sorted(kept) == sorted(set(slots))
    for (_, _, i), tb in zip(kept, unique[4], strict=True):
        # The kept target is the one whose centre lies nearest the cell's centre.
        dists = [abs(float(cx) * 32 - (i + 0.5)) for cx in t[:, 2]]
        assert abs(float(tb[0]) + i - float(t[dists.index(min(dists)), 2]) * 32) < 1e-5


def test_nearest_per_slot() -> None:
    slot = torch.tensor([3, 1, 3, 1, 2])
    dist = torch.tensor([0.5, 0.2, 0.1, 0.2, 0.9])
    assert sorted(nearest_per_slot(slot, dist).tolist()) == [1, 2, 4]


def test_keep_slivers_keeps_a_box_the_crop_cuts_to_a_sliver() -> None:
    import random

    import numpy as np

    from services.detector.data import random_affine

    img = np.zeros((200, 200), np.uint8)
    box = np.array([[80.0, 80.0, 120.0, 120.0]])  # 40 x 40, centred at 100, 100
    flat = dict(degrees=0.0, translate=0.0, scale=0.0)
    # The window's centre at (180, 100): a 100 px output keeps x 130-230, so the box ends 10 px short of it; at
    # (165, 100) the window starts at x 115 and 5 of the box's 40 px stay: an eighth, a sliver.
    for keep, expect in ((False, 0), (True, 1)):
        cfg = AugmentConfig(keep_slivers=keep, **flat)
        _, boxes, kept = random_affine(img, box, 100, cfg, random.Random(0), centre=(165.0, 100.0))
        assert kept.sum() == expect and len(boxes) == expect
    cfg = AugmentConfig(keep_slivers=True, **flat)
    assert random_affine(img, box, 100, cfg, random.Random(0), centre=(180.0, 100.0))[2].sum() == 0
