"""The second pass (services/detector/refine.py): windows, matching, and the mean of three measurements."""

from __future__ import annotations

import numpy as np

from services.detector.refine import RefineConfig, crop_windows, refine

# A dark 40x20 block on a grey 200x300 frame; its true box is (100, 60)-(140, 80).
FRAME = np.full((200, 300), 128, np.uint8)
FRAME[60:80, 100:140] = 20
TRUE = np.array([100.0, 60.0, 140.0, 80.0])


def dark_box_forward(batch: np.ndarray) -> list[np.ndarray]:
    """A stand-in network: in each crop, the bounding box of the dark pixels (crop input pixels), score 0.9."""
    out = []
    for crop in batch[:, 0]:
        ys, xs = np.nonzero(crop < 0.4)
        if not len(xs):
            out.append(np.zeros((0, 6), np.float32))
            continue
        out.append(np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1, 0.9, 0]], np.float32))
    return out


def test_windows_are_square_inside_the_image_and_never_too_small() -> None:
    boxes = np.array([[0, 0, 10, 10], [290, 190, 300, 200], [100, 60, 140, 80], [0, 0, 300, 200]], float)
    win = crop_windows(boxes, (200, 300), scale=1.4, min_side=32)
    x0, y0, side = win.T
    assert (x0 >= 0).all() and (y0 >= 0).all() and (x0 + side <= 300).all() and (y0 + side <= 200).all()
    assert side[0] == side[1] == 32  # tiny boxes get the minimum window
    assert side[2] == 56 and (x0[2], y0[2]) == (92, 42)  # 1.4 x 40, centred on the box
    assert side[3] == 200  # never larger than the image's short side


def test_a_box_becomes_the_mean_of_the_first_pass_and_both_crops() -> None:
    first = np.array([[106.0, 63.0, 146.0, 83.0, 0.8, 0.0]], np.float32)  # 6 px right, 3 px low
    cfg = RefineConfig(size=96)
    out = refine([FRAME], [first], dark_box_forward, cfg)[0]
    # The crops find the true box (to the crop's resampling), so the mean is a third of the way from it.
    expect = (first[0, :4] + 2 * TRUE) / 3
    np.testing.assert_allclose(out[0, :4], expect, atol=0.6)
    assert out[0, 4] == first[0, 4]  # the score is the first pass's
    np.testing.assert_array_equal(first[0, :4], [106, 63, 146, 83])  # the input is not modified


def test_low_scores_and_unmatched_crops_pass_through() -> None:
    faint = np.array([[106.0, 63.0, 146.0, 83.0, 0.1, 0.0]], np.float32)  # below the refine threshold
    np.testing.assert_array_equal(refine([FRAME], [faint], dark_box_forward, RefineConfig())[0], faint)
    far = np.array([[10.0, 150.0, 30.0, 170.0, 0.9, 0.0]], np.float32)  # nothing dark in its window
    np.testing.assert_array_equal(refine([FRAME], [far], dark_box_forward, RefineConfig())[0], far)
    # A box the crop would see less sharply than the first pass: at gain 1, over 96 / 1.4 = 68.6 px.
    big = np.array([[100.0, 60.0, 170.0, 80.0, 0.9, 0.0]], np.float32)  # IoU 0.57 with the block
    np.testing.assert_array_equal(refine([FRAME], [big], dark_box_forward, RefineConfig())[0], big)
    # At the first pass's gain of 0.5 (a 640 frame at 320 input) the same box is refined.
    assert not np.array_equal(refine([FRAME], [big], dark_box_forward, RefineConfig(), [0.5])[0], big)
    none = np.zeros((0, 6), np.float32)
    assert refine([FRAME], [none], dark_box_forward, RefineConfig())[0].shape == (0, 6)


def test_every_frame_of_a_batch_is_refined_in_one_network_call() -> None:
    calls: list[int] = []

    def counting(batch: np.ndarray) -> list[np.ndarray]:
        calls.append(len(batch))
        return dark_box_forward(batch)

    first = np.array([[106.0, 63.0, 146.0, 83.0, 0.8, 0.0]], np.float32)
    outs = refine([FRAME, FRAME], [first, first.copy()], counting, RefineConfig(scales=(1.4, 2.0)))
    assert calls == [8]  # 2 frames x 2 scales x (plain + mirrored)
    np.testing.assert_allclose(outs[0], outs[1])
    np.testing.assert_allclose(outs[0][0, :4], (first[0, :4] + 4 * TRUE) / 5, atol=0.8)
