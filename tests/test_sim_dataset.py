"""Dataset generation: the YOLO layout, the frames.csv contract, 80/10/10 splits, determinism across worker counts."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import msgspec
import pytest

from services.sim.config import CameraConfig, WorldConfig
from services.sim.dataset import assign_splits, generate

REQUIRED = ["frame", "split", "image", "width", "height", "ugv", "x1", "y1", "x2", "y2", "cx", "cy", "area", "aspect", "uav_x", "uav_y", "uav_yaw_deg", "ugv_x", "ugv_y", "theta_deg", "rel_heading_deg", "occluded"]  # fmt: skip

N = 10


def small_config(seed: int) -> WorldConfig:
    return msgspec.structs.replace(WorldConfig(seed=seed), c1=CameraConfig(width=64, height=64))


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ds1")
    generate(out, N, 7, small_config(7), workers=1, progress=False)
    return out


def _read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as fh:
        return list(csv.DictReader(fh))


def test_layout_and_columns(one_worker: Path) -> None:
    rows = _read(one_worker / "frames.csv")
    assert rows and list(rows[0])[: len(REQUIRED)] == REQUIRED
    yaml = (one_worker / "dataset.yaml").read_text()
    for line in ("train: images/train", "val: images/val", "test: images/test", "nc: 1", "names: ['ugv']"):
        assert line in yaml
    images = sorted(one_worker.glob("images/*/*.png"))
    assert len(images) == N
    for r in rows:
        assert (one_worker / r["image"]).exists() and r["image"].startswith(f"images/{r['split']}/")
        x1, y1, x2, y2, w, h = (float(r[k]) for k in ("x1", "y1", "x2", "y2", "width", "height"))
        assert float(r["cx"]) == pytest.approx((x1 + x2) / (2 * w), abs=1e-5)
        assert float(r["area"]) == pytest.approx((x2 - x1) * (y2 - y1) / (w * h), abs=1e-6)
        assert float(r["aspect"]) == pytest.approx((y2 - y1) / (x2 - x1), abs=1e-5)  # height over width
        theta = math.degrees(math.atan2(float(r["ugv_y"]) - float(r["uav_y"]), float(r["ugv_x"]) - float(r["uav_x"])))
        assert float(r["theta_deg"]) == pytest.approx(theta, abs=1e-3)
        assert float(r["rel_heading_deg"]) == pytest.approx(float(r["theta_deg"]), abs=1e-6)  # UAV at yaw 0
    # One YOLO line per row, in the label file beside each image.
    per_frame: dict[str, int] = {}
    for r in rows:
        per_frame[r["image"]] = per_frame.get(r["image"], 0) + 1
    for img in images:
        rel = str(img.relative_to(one_worker))
        label = one_worker / rel.replace("images/", "labels/").replace(".png", ".txt")
        lines = [ln.split() for ln in label.read_text().splitlines()]
        assert len(lines) == per_frame.get(rel, 0)
        assert all(ln[0] == "0" and all(0.0 <= float(v) <= 1.0 for v in ln[1:]) for ln in lines)
    mocap = _read(one_worker / "mocap.csv")
    assert {m["body"] for m in mocap} >= {"uav", "ugv0"} and len({m["frame"] for m in mocap}) == N


def test_splits_are_80_10_10_over_groups() -> None:
    splits = assign_splits(list(range(100)), seed=3)
    counts = {s: sum(1 for v in splits.values() if v == s) for s in ("train", "val", "test")}
    assert counts == {"train": 80, "val": 10, "test": 10}
    assert splits == assign_splits(list(range(100)), seed=3) and splits != assign_splits(list(range(100)), seed=4)


def test_same_output_for_any_worker_count(one_worker: Path, tmp_path: Path) -> None:
    generate(tmp_path, N, 7, small_config(7), workers=2, progress=False, chunk_frames=2)
    for name in ("frames.csv", "mocap.csv", "meta.json"):
        assert (tmp_path / name).read_text() == (one_worker / name).read_text(), name
    # Pixels byte-equal too: which chunks a worker draws, and in what order, varies from run to run, so this
    # holds only because a frame's render does not depend on the renders before it (World._warm_up).
    images = sorted(one_worker.glob("images/*/*.png"))
    assert len(images) == N
    for img in images:
        assert img.read_bytes() == (tmp_path / img.relative_to(one_worker)).read_bytes(), img.name


def test_render_does_not_depend_on_earlier_renders() -> None:
    import numpy as np

    from services.sim.world import World

    with World(small_config(7)) as w:
        w.reset(2083679832)  # frame 0's scene above: without World._warm_up, its third render differs in 133 pixels
        renders = []
        for _ in range(4):
            w.reseed_noise(1)
            renders.append(w.render("c1", boxes=False)[0])
    assert all(np.array_equal(renders[0], r) for r in renders[1:])


def test_ugv_pairs_option_drives_ugvs_in_formation() -> None:
    import numpy as np

    from services.sim.dataset import build_config, parser
    from services.sim.scene import sample_ugvs, view_origin
    from services.sim.trajectory import UnicycleState

    args = ["--out", "x", "--frames", "1", "--ugvs", "3", "--ugv-pairs", "1"]
    cfg = build_config(parser().parse_args(args))
    assert cfg.ugv_pair_share == 1.0
    uav = (0.0, 0.0, 1.5, 0.0)
    ox, oy, _ = view_origin(cfg, uav)
    for seed in range(10):
        first, *rest = sample_ugvs(cfg, np.random.default_rng(seed), uav, 20.0, 3)
        unpaired = sample_ugvs(build_config(parser().parse_args(args[:-2])), np.random.default_rng(seed), uav, 20.0, 1)
        assert first == unpaired[0]  # the first UGV is drawn as without the option
        ugvs = [first, *rest]
        for i, t in enumerate(rest, 1):  # a copy of an earlier UGV's path, moved along the line of sight

            def pair(p: Any, t: Any = t) -> bool:
                gap = math.hypot(t.x - p.x, t.y - p.y)
                off = math.atan2(t.y - p.y, t.x - p.x) - math.atan2(p.y - oy, p.x - ox)
                same = (p.yaw, p.speed, p.kind, p.turn) == (t.yaw, t.speed, t.kind, t.turn)
                return same and 1.1 - 1e-9 <= gap <= 1.8 + 1e-9 and abs(math.sin(off)) <= math.sin(0.5) + 1e-9

            partner = next(p for p in ugvs[:i] if pair(p))
            gap = math.hypot(t.x - partner.x, t.y - partner.y)
            a, b = UnicycleState(partner), UnicycleState(t)
            for k in range(50):  # they keep their offset while driving
                a.advance(0.1 * k, 0.1)
                b.advance(0.1 * k, 0.1)
            assert math.hypot(a.x - b.x, a.y - b.y) == pytest.approx(gap)
    with pytest.raises(SystemExit, match="ugv-pairs"):
        build_config(parser().parse_args(["--out", "x", "--frames", "1", "--ugv-pairs", "1.5"]))


def test_obstacle_screens_option_sets_obstacles_on_the_line_of_sight() -> None:
    import numpy as np

    from services.sim.dataset import build_config, parser
    from services.sim.scene import sample_obstacles, view_distances, view_origin

    base = ["--out", "x", "--frames", "1", "--obstacles", "4"]
    plain, screened = (build_config(parser().parse_args(base + extra)) for extra in ([], ["--obstacle-screens", "1"]))
    assert screened.obstacle_screen_share == 1.0
    uav, ugvs = (0.0, 0.0, 1.5, 0.0), [(5.0, 1.0), (7.0, -2.0)]
    ox, oy, _ = view_origin(screened, uav)
    lo = view_distances(screened, uav[2], 20.0)[0]
    off = build_config(parser().parse_args(base + ["--obstacle-screens", "0"]))
    for seed in range(10):

        def draw(cfg: WorldConfig, n: int, seed: int = seed) -> tuple[Any, ...]:
            return sample_obstacles(cfg, np.random.default_rng(seed), uav, 20.0, n, list(ugvs))

        assert draw(off, 4) == draw(plain, 4)  # share 0 draws the original scenes
        assert len(draw(screened, 4)) == 4  # where no screen fits (1.4 m apart) the obstacle goes anywhere in view
        for ob in draw(screened, 1):  # in front of one UGV: 1.2-2.2 m nearer, up to 0.5 m aside, past the near edge

            def screens(u: tuple[float, float], ob: Any = ob) -> bool:
                bearing = math.atan2(u[1] - oy, u[0] - ox)
                along = (ob.x - ox) * math.cos(bearing) + (ob.y - oy) * math.sin(bearing)
                aside = -(ob.x - ox) * math.sin(bearing) + (ob.y - oy) * math.cos(bearing)
                nearer = math.hypot(u[0] - ox, u[1] - oy) - along
                return 1.2 - 1e-9 <= nearer <= 2.2 + 1e-9 and abs(aside) <= 0.5 + 1e-9 and along >= lo

            assert any(screens(u) for u in ugvs)
    with pytest.raises(SystemExit, match="obstacle-screens"):
        build_config(parser().parse_args(base + ["--obstacle-screens", "-0.1"]))


def test_contact_sheet(one_worker: Path) -> None:
    from services.sim.show import contact_sheet

    sheet = contact_sheet(one_worker, n=6, cols=3, size=64, seed=1)
    assert sheet.shape == (128, 192, 3) and sheet.dtype.name == "uint8"
    assert (sheet[..., 1] > sheet[..., 0] + 100).any()  # green boxes were drawn


def test_ugv_distance_option_bounds_where_ugvs_start() -> None:
    import numpy as np

    from services.sim.dataset import build_config, parser
    from services.sim.scene import sample_ugvs, view_origin

    cfg = build_config(parser().parse_args(["--out", "x", "--frames", "1", "--ugv-distance", "2-3.5"]))
    assert cfg.ugv_distance_m == (2.0, 3.5)
    uav = (0.0, 0.0, 1.5, 0.0)
    ox, oy, _ = view_origin(cfg, uav)
    rng = np.random.default_rng(0)
    starts = [t for _ in range(20) for t in sample_ugvs(cfg, rng, uav, 20.0, 3)]
    assert starts and all(2.0 - 1e-6 <= math.hypot(t.x - ox, t.y - oy) <= 3.5 + 1e-6 for t in starts)
    with pytest.raises(SystemExit, match="ugv-distance"):
        build_config(parser().parse_args(["--out", "x", "--frames", "1", "--ugv-distance", "4-2"]))


def test_amodal_sets_label_the_whole_ugv_and_keep_the_visible_box(tmp_path: Path) -> None:
    cfg = WorldConfig(
        seed=7, c1=CameraConfig(width=160, height=160), amodal_boxes=True, obstacle_count=(3, 5), ugv_count=(3, 5)
    )
    generate(tmp_path, N, 7, cfg, workers=1, progress=False)
    rows = _read(tmp_path / "frames.csv")
    assert rows and {"vx1", "vy1", "vx2", "vy2"} <= set(rows[0])
    assert any(r["x1"] != r["vx1"] or r["x2"] != r["vx2"] for r in rows)  # some UGV is partly hidden
    for r in rows:
        whole = [int(r[k]) for k in ("x1", "y1", "x2", "y2")]
        seen = [int(r[k]) for k in ("vx1", "vy1", "vx2", "vy2")]
        assert whole[0] <= seen[0] and whole[1] <= seen[1] and whole[2] >= seen[2] and whole[3] >= seen[3]
        label = tmp_path / r["image"].replace("images/", "labels/").replace(".png", ".txt")
        w, h = int(r["width"]), int(r["height"])
        want = [(whole[0] + whole[2]) / (2 * w), (whole[1] + whole[3]) / (2 * h)]
        assert any(
            abs(float(ln.split()[1]) - want[0]) < 1e-5 and abs(float(ln.split()[2]) - want[1]) < 1e-5
            for ln in label.read_text().splitlines()
        )


def test_ugv_path_clear_option_reaches_the_world_config() -> None:
    from services.sim.dataset import build_config, parser

    base = ["--out", "x", "--frames", "1"]
    # By default UGVs keep clear for the whole detection episode, at least 4 s; 0 draws the old sets again.
    assert build_config(parser().parse_args(base)).ugv_path_clear_s == 4.0
    assert build_config(parser().parse_args(base + ["--episode-frames", "50"])).ugv_path_clear_s == 10.0
    assert build_config(parser().parse_args(base + ["--episode-frames", "4"])).ugv_path_clear_s == 4.0
    for still in ("landing", "collision"):  # still scenes: nothing drives between frames
        assert build_config(parser().parse_args(base + ["--task", still])).ugv_path_clear_s == 0.0
    assert build_config(parser().parse_args(base + ["--ugv-path-clear", "0"])).ugv_path_clear_s == 0.0
    assert build_config(parser().parse_args(base + ["--ugv-path-clear", "2.5"])).ugv_path_clear_s == 2.5
    with pytest.raises(SystemExit, match="ugv-path-clear"):
        build_config(parser().parse_args(base + ["--ugv-path-clear", "-1"]))
