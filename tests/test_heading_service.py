"""The heading service: core contract without a network, then the real process over a real Zenoh router."""

from __future__ import annotations

import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import stop, uavugv, wait_until

from schemas.messages import Box, Detections, Header, HeadingEstimate
from services.heading.core import HeadingCore
from services.heading.features import box_features
from services.heading.model import ModelConfig, TrainConfig
from services.heading.settings import HeadingSettings
from services.heading.synth import generate, write
from services.heading.train import fit
from services.runtime import Node, NodeSettings


def small_model(path: Path) -> Path:
    rows = generate(400, 5)
    xyxy = np.array([[r["x1"], r["y1"], r["x2"], r["y2"]] for r in rows], float)
    y = np.array([r["rel_heading_deg"] for r in rows], float)
    fit(box_features(xyxy, 640, 640, "paper"), y, ModelConfig("paper", (32, 16), True), TrainConfig(epochs=30)).save(
        path
    )
    return path


def detections(seq: int, boxes: list[list[float]], valid: bool = True) -> Detections:
    return Detections(
        header=Header(stamp_ns=1_000_000_000 + seq * 33_333_333, seq=seq, source="detector", valid=valid),
        frame_seq=seq,
        width=640,
        height=640,
        boxes=[Box(bbox_xyxy_px=(b[0], b[1], b[2], b[3]), confidence=0.9) for b in boxes],
    )


def test_core_tracks_predicts_and_goes_stale(tmp_path: Path) -> None:
    core = HeadingCore.from_settings(HeadingSettings(weights=str(small_model(tmp_path / "h.json")), stale_age_s=0.5))
    left, right = [100.0, 300.0, 200.0, 360.0], [440.0, 300.0, 540.0, 360.0]
    outs = [core.update(detections(k, [left, right]), now_s=k * 0.033) for k in range(5)]
    last = outs[-1]
    assert last.valid and last.frame_seq == 4 and len(last.targets) == 2
    by_x = sorted(last.targets, key=lambda t: t.bbox_xyxy_px[0])
    assert by_x[0].heading_deg > 5 > -5 > by_x[1].heading_deg  # REP-103: the left UGV is at positive heading
    assert {t.track_id for t in outs[1].targets} == {t.track_id for t in last.targets}
    assert core.ann_ms_ema > 0.0  # measured (its size is the bench's business, not a test's)
    assert core.idle(0.2) is None
    stale = core.idle(5.0)
    assert stale is not None and not stale.valid and stale.targets == []
    assert not core.update(detections(5, [left], valid=False), now_s=5.1).valid


def test_core_flags_boxes_at_the_frame_edge(tmp_path: Path) -> None:
    core = HeadingCore.from_settings(HeadingSettings(weights=str(small_model(tmp_path / "h.json")), crop=False))
    inside, cut = [100.0, 300.0, 200.0, 360.0], [540.0, 520.0, 640.0, 640.0]  # cut: right and bottom borders
    out = [core.update(detections(k, [inside, cut]), now_s=k * 0.033) for k in range(3)][-1]
    flags = {t.bbox_xyxy_px[0] < 320: t.at_edge for t in out.targets}
    assert flags == {True: False, False: True}


def test_service_over_zenoh(router: str, tmp_path: Path) -> None:
    weights = small_model(tmp_path / "h.json")
    proc = uavugv(
        "run",
        "heading",
        "--connect",
        router,
        "--weights",
        str(weights),
        "--no-crop",  # the box model's path; the crop model's has its own test below
        "--stale-age-s",
        "0.3",
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    got: list[HeadingEstimate] = []
    lock = threading.Lock()
    try:
        with Node("test", NodeSettings(connect=[router]), install_signals=False) as node:
            inbox = node.subscribe("heading")
            pub = node.publisher("detections", vehicle="uav1")
            seq = {"n": 0}

            def pump() -> bool:
                k = seq["n"]
                seq["n"] += 1
                pub.put(detections(k, [[100.0 + k % 3, 300.0, 200.0 + k % 3, 360.0]]))  # left of centre
                with lock:
                    got.extend(m for _, m in inbox.drain())
                    return any(m.header.valid and m.targets for m in got)

            wait_until(pump, 30, "a valid heading estimate")
            with lock:
                first = next(m for m in got if m.header.valid and m.targets)
            assert first.targets[0].heading_deg > 0 and first.targets[0].track_id >= 1

            def invalid_after_silence() -> bool:
                with lock:
                    got.extend(m for _, m in inbox.drain())
                    return any(not m.header.valid for m in got[got.index(first) :])

            wait_until(invalid_after_silence, 10, "an invalid estimate once detections stop")
    finally:
        rc = stop(proc, 10)
    assert rc == 0


def test_core_uses_the_crop_model_when_the_frame_is_at_hand(tmp_path: Path) -> None:
    from services.heading import crop
    from services.heading.baseline import Camera
    from services.heading.dataset import load_rows
    from services.heading.synth import render, ugv_corners, write

    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "img", generate(40, 7, cam), cam, 60.0, images=True)
    rows = load_rows(data)
    crops = crop.crops_for(rows, data, rows.xyxy, cache_dir=None)
    model = crop.train_crop(crops, rows.xyxy, rows.heading_deg, rows, "geo", cam, epochs=1, width=8)
    ckpt = crop.save_crop(model, tmp_path / "c.pt", 8, {})
    settings = HeadingSettings(weights=str(small_model(tmp_path / "h.json")), crop_weights=str(ckpt))
    core = HeadingCore.from_settings(settings)
    image = render(cam, ugv_corners(4.0, 0.8, 0.3), 0)
    b = [float(v) for v in np.argwhere(image > 150)[:, ::-1].min(0)] + [
        float(v) for v in np.argwhere(image > 150)[:, ::-1].max(0)
    ]
    for k in range(3):
        out = core.update(detections(k, [b]), now_s=k * 0.033, image=image if k != 1 else None)
    assert core.crop_used == 2 and core.crop_fallback == 1
    assert len(out.targets) == 1 and np.isfinite(out.targets[0].heading_deg)
    # Loaded ahead (the service does, before it says it is up), the model gets its camera from the first frame.
    warm = HeadingCore.from_settings(settings)
    warm.warm()
    assert warm._crop is not None and warm._crop.camera is None
    for k in range(3):
        again = warm.update(detections(k, [b]), now_s=k * 0.033, image=image if k != 1 else None)
    assert warm._crop.camera is not None
    assert again.targets[0].heading_deg == pytest.approx(out.targets[0].heading_deg, abs=1e-6)
    # save_crop wrote the ONNX export beside the checkpoint; ONNX Runtime and torch give the same headings.
    onnx, torch_ = crop.load_crop(ckpt, cam), crop.load_crop(ckpt, cam, backend="torch")
    assert onnx.session is not None and torch_.session is None
    some = rows.take(np.arange(len(rows)) < 8)
    pair = [m.predict(crops[:8], rows.xyxy[:8], some) for m in (onnx, torch_)]
    np.testing.assert_allclose(pair[0], pair[1], atol=1e-4)


def test_core_reads_the_crop_through_the_refiner_its_model_names(tmp_path: Path) -> None:
    from services.heading import crop, refiner
    from services.heading.baseline import Camera
    from services.heading.dataset import load_rows
    from services.heading.synth import render, ugv_corners, write

    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "img", generate(20, 7, cam), cam, 60.0, images=True)
    rows = load_rows(data)
    model = crop.train_crop(crop.crops_for(rows, data, rows.xyxy, cache_dir=None), rows.xyxy, rows.heading_deg,
                            rows, "geo", cam, epochs=1, width=8)  # fmt: skip
    wide = refiner.crops_for(rows, data, rows.xyxy, refiner.SIZE, None, "fill", refiner.PAD)
    model.refiner = refiner.train_refiner(wide, rows.xyxy, rows.xyxy, rows.width, rows.height, epochs=1, net_width=8)
    ckpt = crop.save_crop(model, tmp_path / "c.pt", 8, {})
    assert (tmp_path / crop.REFINER_FILE).exists() and (tmp_path / crop.REFINER_FILE).with_suffix(".onnx").exists()
    base = dict(weights=str(small_model(tmp_path / "h.json")), crop_weights=str(ckpt))
    image = render(cam, ugv_corners(4.0, 0.8, 0.3), 0)
    ys, xs = np.nonzero(image > 150)
    b = [float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())]
    seen: list[np.ndarray] = []
    on = HeadingCore.from_settings(HeadingSettings(**base))
    on.warm()
    assert on._crop.refiner is not None
    real = on._crop.refiner.refine
    on._crop.refiner.refine = lambda img, xyxy: seen.append(xyxy) or real(img, xyxy)
    off = HeadingCore.from_settings(HeadingSettings(**base, refiner=False))
    for k in range(3):
        got = on.update(detections(k, [b]), now_s=k * 0.033, image=image)
        want = off.update(detections(k, [b]), now_s=k * 0.033, image=image)
    assert len(seen) == 3 and off._crop.refiner is None
    # the published box is the tracked one, whatever box the heading was read from
    assert got.targets[0].bbox_xyxy_px == pytest.approx(want.targets[0].bbox_xyxy_px)
    assert np.isfinite(got.targets[0].heading_deg)


def test_service_uses_frames_for_the_crop_model_over_zenoh(router: str, tmp_path: Path) -> None:
    from schemas.messages import Frame, ServiceStatus
    from services.heading import crop
    from services.heading.baseline import Camera
    from services.heading.dataset import load_rows
    from services.heading.synth import render, ugv_corners, write

    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "img", generate(30, 8, cam), cam, 60.0, images=True)
    rows = load_rows(data)
    crops = crop.crops_for(rows, data, rows.xyxy, cache_dir=None)
    ckpt = crop.save_crop(crop.train_crop(crops, rows.xyxy, rows.heading_deg, rows, "box", None, 1, width=8),
                          tmp_path / "c.pt", 8, {})  # fmt: skip
    image = render(cam, ugv_corners(4.0, 0.8, 0.3), 0)
    ys, xs = np.nonzero(image > 150)
    box = [float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())]
    proc = uavugv("run", "heading", "--connect", router, "--weights", str(small_model(tmp_path / "h.json")),
                  "--crop-weights", str(ckpt), "--status-period-s", "0.2",
                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    try:
        with Node("test", NodeSettings(connect=[router]), install_signals=False) as node:
            status = node.subscribe("status")
            frames, dets = node.publisher("frame_c1"), node.publisher("detections")
            seq = {"n": 0}

            def pump() -> bool:
                k = seq["n"]
                seq["n"] += 1
                frames.put(Frame(header=Header(stamp_ns=1_000_000_000 + k, seq=k, source="camera"), camera="c1",
                                 width=640, height=640, encoding="mono8", data=image.tobytes()))  # fmt: skip
                dets.put(detections(k, [box]))
                got: list[ServiceStatus] = [m for _, m in status.drain() if m.service == "heading"]
                return any(m.metrics.get("crop_used", 0) >= 1 for m in got)

            wait_until(pump, 60, "the heading service to use the crop model")
    finally:
        stop(proc, 10)


def test_crop_training_takes_several_datasets(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import json

    from services.heading import crop
    from services.heading.baseline import Camera
    from services.heading.dataset import load_rows

    monkeypatch.setattr(crop, "CACHE", tmp_path / "cache")
    cam = Camera.from_fov(640, 640)
    dirs = [write(tmp_path / f"d{i}", generate(24, 10 + i, cam), cam, 60.0, images=True) for i in range(2)]
    parts = [load_rows(d) for d in dirs]
    rc = crop.main(
        ["--data", ",".join(map(str, dirs)), "--out", str(tmp_path / "run")]
        + ["--features", "geo", "--epochs", "1", "--width", "8"]
    )
    assert rc == 0
    report = json.loads((tmp_path / "run" / "train.json").read_text())
    assert report["train_rows"] == sum(int((p.clean & (p.split == "train")).sum()) for p in parts)
    assert report["val"]["n"] + report["test"]["n"] == sum(int((p.clean & (p.split != "train")).sum()) for p in parts)
    with pytest.raises(SystemExit, match="--boxes"):
        crop.main(["--data", str(dirs[0]), "--out", str(tmp_path / "bad"), "--boxes", "truth,gt"])


def test_crop_training_adds_more_detectors_boxes_as_train_rows(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import json

    from services.heading import crop, train
    from services.heading.baseline import Camera
    from services.heading.dataset import load_rows

    monkeypatch.setattr(crop, "CACHE", tmp_path / "cache")
    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "d", generate(24, 12, cam), cam, 60.0, images=True)
    other = tmp_path / "other.onnx"
    other.write_bytes(b"weights")
    asked: list[str | None] = []

    def fake_detector(rows, data_dir, source, weights, second_pass=True):  # boxes 4 px right, one UGV missed
        if source == "truth":
            return rows.xyxy, np.ones(len(rows), bool)
        asked.append(weights)
        found = np.ones(len(rows), bool)
        found[0] = False
        return rows.xyxy + np.array([4.0, 0.0, 4.0, 0.0]), found

    monkeypatch.setattr(train, "boxes_for", fake_detector)
    base = ["--data", str(data), "--boxes", "truth,detector", "--features", "geo", "--epochs", "1", "--width", "8"]
    assert crop.main(base + ["--out", str(tmp_path / "one")]) == 0
    assert crop.main(base + ["--out", str(tmp_path / "two"), "--more-detectors", str(other)]) == 0
    one, two = (json.loads((tmp_path / r / "train.json").read_text()) for r in ("one", "two"))
    rows = load_rows(data)
    in_train = rows.clean & (rows.split == "train")
    # the other detector's matched boxes are extra train rows; what is reported is unchanged
    assert two["train_rows"] - one["train_rows"] == int(in_train[1:].sum())
    assert asked == [None, None, str(other)] and two["more_detectors"] == [str(other)]
    assert two["val"]["n"] == one["val"]["n"] and two["test"]["n"] == one["test"]["n"]
    with pytest.raises(SystemExit, match="--more-detectors"):
        crop.main(base + ["--out", str(tmp_path / "bad"), "--more-detectors", str(tmp_path / "none.onnx")])


def test_core_splits_a_box_round_two_ugvs_before_tracking(tmp_path: Path) -> None:
    from services.heading import crop, pairs
    from services.heading.baseline import Camera
    from services.heading.dataset import load_rows
    from services.heading.synth import render, ugv_corners, write

    cam = Camera.from_fov(640, 640)
    data = write(tmp_path / "img", generate(20, 7, cam), cam, 60.0, images=True)
    rows = load_rows(data)
    model = crop.train_crop(crop.crops_for(rows, data, rows.xyxy, cache_dir=None), rows.xyxy, rows.heading_deg,
                            rows, "geo", cam, epochs=1, width=8)  # fmt: skip
    ckpt = crop.save_crop(model, tmp_path / "c.pt", 8, {})
    always = pairs.save_splitter(pairs.PairSplitter(pairs.build(8), width=8, threshold=0.0), tmp_path / "p.pt", {})
    base = dict(weights=str(small_model(tmp_path / "h.json")), crop_weights=str(ckpt), pairs_weights=str(always))
    image = render(cam, ugv_corners(4.0, 0.8, 0.3), 0)
    ys, xs = np.nonzero(image > 150)
    b = [float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())]
    on, off, above = (
        HeadingCore.from_settings(HeadingSettings(**base)),
        HeadingCore.from_settings(HeadingSettings(**base, pairs=False)),
        HeadingCore.from_settings(HeadingSettings(**base, pairs_threshold=1.0)),  # set above the checkpoint's 0
    )
    for k in range(3):
        got = on.update(detections(k, [b]), now_s=k * 0.033, image=image)
        want = off.update(detections(k, [b]), now_s=k * 0.033, image=image)
        above.update(detections(k, [b]), now_s=k * 0.033, image=image)
    assert on.pairs_split == 3 and off.pairs_split == 0 and off._pairs is None and above.pairs_split == 0
    assert len(got.targets) == 2 and len(want.targets) == 1  # each part its own track
    on.update(detections(3, [b]), now_s=0.1, image=None)  # no frame: nothing to look at, nothing split
    assert on.pairs_split == 3
    # the offline tools take the same splitter from the same settings, and hold every frame (no crop model asked)
    from services.heading.core import pairs_path

    assert pairs_path(HeadingSettings(pairs_weights=str(always), crop=False), live=False) == always
    assert pairs_path(HeadingSettings(pairs_weights=str(always), crop=False)) is None
