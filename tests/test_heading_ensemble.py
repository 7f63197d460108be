"""Crop models averaged as one network (ensemble.py): the mean of its members, loaded like one crop model."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from services.heading import crop, ensemble
from services.heading.baseline import Camera
from services.heading.dataset import load_rows
from services.heading.synth import generate, write

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def two_models(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[Path], np.ndarray, object]:
    """Two tiny geo crop models trained on one rendered set with different seeds and widths (members may differ
    in width: each keeps its own), saved as crop checkpoints."""
    tmp = tmp_path_factory.mktemp("ens")
    cam = Camera.from_fov(640, 640)
    data = write(tmp / "img", generate(40, 11, cam), cam, 60.0, images=True)
    rows = load_rows(data)
    crops = crop.crops_for(rows, data, rows.xyxy, cache_dir=None)
    paths = []
    for seed, width in ((0, 8), (1, 12)):
        model = crop.train_crop(crops, rows.xyxy, rows.heading_deg, rows, "geo", cam, epochs=2, width=width, seed=seed)
        model.edge = "fill"
        (tmp / f"m{seed}").mkdir()
        paths.append(crop.save_crop(model, tmp / f"m{seed}" / "heading_crop.pt", width, {}))
    return paths, crops, rows


def test_the_ensemble_predicts_its_members_mean_in_torch_and_onnx(two_models, tmp_path: Path) -> None:
    paths, crops, rows = two_models
    cam = Camera.from_fov(640, 640)
    members = [crop.load_crop(p, cam, backend="torch") for p in paths]
    each = [m.predict(crops, rows.xyxy, rows) for m in members]
    assert np.abs(each[0] - each[1]).max() > 1e-3  # two seeds: two different models, so the mean means something
    path = ensemble.save_ensemble(members, tmp_path / "e" / "heading_crop.pt", [])
    for backend in ("torch", "onnx"):
        model = crop.load_crop(path, cam, backend=backend)
        assert (model.session is not None) == (backend == "onnx")
        assert (model.edge, model.pad, model.size, model.features) == ("fill", crop.PAD, crop.SIZE, "geo")
        got = model.predict(crops, rows.xyxy, rows)
        np.testing.assert_allclose(got, np.mean(each, axis=0), atol=1e-4)


def test_members_that_cut_or_read_boxes_differently_are_refused(two_models) -> None:
    paths, _, _ = two_models
    a, b = (crop.load_crop(p, None, backend="torch") for p in paths)
    with pytest.raises(ValueError, match="at least two"):
        ensemble.combine([a])
    b.pad = 0.4
    with pytest.raises(ValueError, match="pad"):
        ensemble.combine([a, b])
    b.pad, b.refiner = a.pad, object()
    with pytest.raises(ValueError, match="refiner"):
        ensemble.combine([a, b])
    b.refiner = None
    with pytest.raises(ValueError, match="itself an ensemble"):
        ensemble.combine([a, ensemble.combine([a, b])])


def test_the_cli_builds_it_and_the_heading_service_core_runs_it(two_models, tmp_path: Path) -> None:
    from test_heading_service import detections, small_model

    from services.heading.core import HeadingCore
    from services.heading.settings import HeadingSettings
    from services.heading.synth import render, ugv_corners

    paths, _, _ = two_models
    run = [sys.executable, "-m", "services.cli", "build", "heading-ensemble"]
    members = ",".join(str(p) for p in paths)
    out = subprocess.run(
        [*run, "--members", members, "--out", str(tmp_path / "e")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert [m["path"] for m in summary["members"]] == [str(p) for p in paths]
    assert (tmp_path / "e" / "ensemble.json").exists() and (tmp_path / "e" / "heading_crop.onnx").exists()
    assert ensemble.network_count(crop.load_crop(summary["out"], None)) == 2
    assert ensemble.network_count(crop.load_crop(paths[0], None)) == 1
    bad = subprocess.run(
        [*run, "--members", f"{paths[0]},{tmp_path / 'nope.pt'}", "--out", str(tmp_path / "x")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode != 0 and "nope.pt" in bad.stderr and not (tmp_path / "x").exists()

    cam = Camera.from_fov(640, 640)
    image = render(cam, ugv_corners(4.0, 0.8, 0.3), 0)
    ys, xs = np.nonzero(image > 150)
    box = [float(xs.min()), float(ys.min()), float(xs.max()), float(ys.max())]
    headings = []
    for weights in (summary["out"], *map(str, paths)):
        core = HeadingCore.from_settings(
            HeadingSettings(weights=str(small_model(tmp_path / "h.json")), crop_weights=weights)
        )
        for k in range(2):
            est = core.update(detections(k, [box]), now_s=k * 0.033, image=image)
        assert core.crop_used == 2
        headings.append(est.targets[0].heading_deg)
    assert headings[0] == pytest.approx((headings[1] + headings[2]) / 2, abs=1e-4)
