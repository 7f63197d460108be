"""The shipped heading model in the closed loop: its adapter (settings, crop path) and a short run that must land
aligned (C1 rendered small: the model reads mask boxes)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

pytest.importorskip("pybullet")

from services.evaluate import closedloop as cl  # noqa: E402
from services.evaluate.inputs import Stack  # noqa: E402
from services.heading.core import SHIPPED  # noqa: E402

CROP = SHIPPED.parent / "heading_crop.pt"
OTHERS = {"detector": "truth", "collision": "truth", "landing": "truth"}


@pytest.mark.timeout(300)  # two rendered trials with the crop model: ~30 s idle, far more on a loaded machine
@pytest.mark.skipif(not SHIPPED.exists(), reason="no shipped heading model")
def test_heading_model_flies_the_loop(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    inputs = "heading=model," + ",".join(f"{k}={v}" for k, v in OTHERS.items())
    rc = cl.main(
        [
            "--json",
            "--out",
            str(tmp_path),
            "--inputs",
            inputs,
            "--trials",
            "2",
            "--seed",
            "40006",  # 40006, 40007: two approaches of 14 and 20 scored frames
            "--no-plot",
            "--c1-size",
            "320",
        ]
    )
    assert rc == 0
    out = json.loads([ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("{")][-1])
    assert out["inputs"]["heading"] == "model"
    assert out["heading_settings"] == {"smoothing": "none"}
    assert out["success_rate"] == 1.0 and out["collisions"] == 0


@pytest.mark.skipif(not CROP.exists(), reason="no shipped crop model")
def test_crop_weights_make_the_loop_render_c1() -> None:
    stack = Stack(want={"heading": "model", **OTHERS}, weights={"heading": str(CROP)})
    assert stack.sources["heading"] == "model"
    assert stack.needs_image("c1") and not stack.needs_image("c2")
    box = Stack(want={"heading": "model", **OTHERS})
    assert box.needs_image("c1")  # a box model gets the mask boxes it was trained on, not the projected cuboid
    truth = Stack(want={"heading": "truth", **OTHERS})
    assert not truth.needs_image("c1")


@pytest.mark.skipif(not SHIPPED.exists(), reason="no shipped heading model")
def test_heading_settings_are_validated() -> None:
    with pytest.raises(RuntimeError, match="smoothing"):
        Stack(want={"heading": "model", **OTHERS}, heading_settings={"smoothing": "bogus"})
