"""The paper's augmentations (services/common/augment.py): labels move with the pixels."""

from __future__ import annotations

import numpy as np

from services.common.augment import AugmentConfig, affine, augment, hflip, vflip


def scene(boxes: list[tuple[int, int, int, int]], size: int = 128) -> np.ndarray:
    img = np.zeros((size, size), np.uint8)
    for x1, y1, x2, y2 in boxes:
        img[y1:y2, x1:x2] = 200
    return img


def mask_box(img: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(img > 100)
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)


def test_flips_move_boxes_with_pixels() -> None:
    b = np.array([[10.0, 20.0, 40.0, 35.0]])
    img = scene([(10, 20, 40, 35)])
    for fn in (hflip, vflip):
        out, ob = fn(img, b)
        np.testing.assert_allclose(ob[0], mask_box(out))
        back, bb = fn(out, ob)
        assert np.array_equal(back, img) and np.allclose(bb, b)


def test_rotation_and_translation_keep_boxes_on_the_object() -> None:
    img = scene([(50, 60, 70, 72)])
    b = np.array([[50.0, 60.0, 70.0, 72.0]])
    out, ob = affine(img, b, degrees=3.0, dx=6.0, dy=-4.0)
    # A rotated rectangle's box is the box of its rotated corners: equal to the mask's within interpolation.
    assert np.abs(ob[0] - mask_box(out)).max() <= 1.5


def test_augment_clips_drops_and_flips_headings() -> None:
    img = scene([(2, 40, 12, 50), (60, 60, 90, 80)])
    boxes = np.array([[-40.0, 40.0, 12.0, 50.0], [60.0, 60.0, 90.0, 80.0]])  # the first is mostly outside already
    cfg = AugmentConfig(hflip=1.0, degrees=0.0, translate=0.0, brightness=0.0)
    out, ob, keep, head = augment(img, boxes, np.random.default_rng(0), cfg, headings=np.array([5.0, -12.5]))
    assert keep.tolist() == [False, True]
    assert head is not None and head.tolist() == [-5.0, 12.5]  # mirrored scene: bearings change sign
    np.testing.assert_allclose(ob[1], [128 - 90, 60, 128 - 60, 80])
    a = augment(img, boxes, np.random.default_rng(3))
    b = augment(img, boxes, np.random.default_rng(3))
    assert np.array_equal(a[0], b[0]) and np.allclose(a[1], b[1])  # seeded: reproducible


def test_brightness_saturates() -> None:
    img = np.full((8, 8), 200, np.uint8)
    cfg = AugmentConfig(hflip=0.0, degrees=0.0, translate=0.0, brightness=0.9)
    out = augment(img, np.zeros((0, 4)), np.random.default_rng(1), cfg)[0]
    assert out.dtype == np.uint8 and out.max() <= 255 and len(np.unique(out)) == 1
