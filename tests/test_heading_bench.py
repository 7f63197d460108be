"""`uavugv bench heading`: every model runs inside the service's update, and the crop model really reads crops."""

from __future__ import annotations

import pytest

from services.heading.bench import bench, main
from services.heading.core import SHIPPED_CROP


def test_bench_times_each_model_inside_the_service_update() -> None:
    report = bench([str(SHIPPED_CROP)], n_boxes=2, frames=3, rounds=2)
    results = report["results"]
    assert list(results) == ["paper", "box", f"crop:{SHIPPED_CROP}", f"crop+pairs:{SHIPPED_CROP}"]
    assert report["frames_per_model"] == 6
    for r in results.values():
        assert 0 < r["ann"]["p50_ms"] <= r["ann"]["p99_ms"]
        assert r["ann"]["p50_ms"] <= r["update"]["p50_ms"]  # the model's part is inside the whole update
    # 10 warm-up frames and 6 timed ones, all through the crop model (none fell back to the box model)
    assert results[f"crop:{SHIPPED_CROP}"]["crop_frames"] == 16
    assert results[f"crop+pairs:{SHIPPED_CROP}"]["crop_frames"] == 16
    assert results["box"]["crop_frames"] == 0


def test_bench_names_a_missing_checkpoint(tmp_path) -> None:
    with pytest.raises(SystemExit, match="no crop checkpoint"):
        main(["--crop-weights", str(tmp_path / "none.pt"), "--frames", "1"])
    with pytest.raises(SystemExit, match="at least 1"):
        main(["--boxes", "0"])
