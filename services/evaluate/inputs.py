"""The controller's inputs in the closed loop: each from its service's model when that exists, else from the
simulator's ground truth, and the JSON says which (`inputs: {detector: "model"|"truth", ...}`).

Truth inputs are what a perfect model would publish:
- detector: every UGV box the segmentation mask shows in C1 (confidence 1);
- heading: the UGV's true relative bearing (REP-103), track id = the UGV's index;
- collision: probability 1 when an obstacle tall enough to reach the UAV lies in a corridor ahead within
  `corridor_m`, steering towards the free side;
- landing: the biggest pad box in C2, its centre offset and apparent width.
The model adapters call the services' own inference classes; services never import each other, but the evaluator
composes them, as the launcher composes their processes.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import msgspec
import numpy as np

from schemas.messages import Box, CollisionRisk, Detections, Header, HeadingEstimate, HeadingTarget, LandingStatus
from services.common.boxes import at_edge

log = logging.getLogger(__name__)
Source = Literal["model", "truth"]
NAMES = ("detector", "heading", "collision", "landing")


@dataclass
class Det:
    xyxy: tuple[float, float, float, float]
    conf: float
    truth: str | None = None  # the UGV this box is of, when known (truth boxes, or IoU-matched)


def iou(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def _xyxy(b: Any) -> tuple[float, float, float, float]:
    x1, y1, x2, y2 = b.xyxy
    return float(x1), float(y1), float(x2), float(y2)


def match_truth(dets: list[Det], truth: list[Any], thr: float = 0.3) -> None:
    """Name each detection after the truth UGV box it overlaps most (IoU ≥ thr), greedily."""
    used: set[str] = set()
    for d in sorted(dets, key=lambda d: -d.conf):
        best = max(
            ((iou(d.xyxy, tuple(map(float, b.xyxy))), b.name) for b in truth if b.name not in used), default=(0.0, "")
        )
        if best[0] >= thr:
            d.truth = best[1]
            used.add(best[1])


def _hdr(seq: int, source: str, valid: bool = True) -> Header:
    return Header(stamp_ns=time.time_ns(), seq=seq, source=source, valid=valid)


@dataclass
class Stack:
    """The perception half of the loop. `sources` picks model or truth per input (`auto`: model if it loads)."""

    want: dict[str, str] = field(default_factory=dict)
    corridor_m: float = 2.0
    corridor_half_m: float = 0.55
    heading_noise_deg: float = 0.0  # Gaussian noise on truth headings: a stand-in for a model's error
    weights: dict[str, str] = field(default_factory=dict)  # per input, a checkpoint instead of the shipped one
    # HeadingSettings for the model. Smoothing off by default: the alpha-beta filter (tuned for a still camera at
    # 30 Hz) takes the UAV's own yaw for target motion, overshoots and drove the yaw loop into a limit cycle at
    # 10 fps (10 trials, seed 40000: success 0.1 with it, 0.8 without). `--heading-set smoothing=alpha_beta`.
    heading_settings: dict[str, Any] = field(default_factory=lambda: {"smoothing": "none"})
    sources: dict[str, Source] = field(default_factory=dict)
    notes: dict[str, str] = field(default_factory=dict)
    det_ms: list[float] = field(default_factory=list)
    heading_crop_frames: list[int] = field(default_factory=lambda: [0, 0])  # crop model used / box fallback

    def __post_init__(self) -> None:
        self._models: dict[str, Any] = {}
        self._heading_crop = False
        self._rng = np.random.default_rng(0)
        for name in NAMES:
            want = self.want.get(name, "auto")
            self.sources[name] = "truth"
            if want == "truth":
                self.notes[name] = "asked for truth"
                continue
            try:
                self._models[name] = getattr(self, f"_load_{name}")()
                self.sources[name] = "model"
            except Exception as exc:  # a missing package, weights file or API: fall back, and say why
                if want == "model":
                    raise RuntimeError(f"{name} model asked for but unavailable: {exc}") from exc
                self.notes[name] = f"truth: {type(exc).__name__}: {exc}"[:200]
                log.info("closed loop: %s from ground truth (%s)", name, self.notes[name])

    # --- model loaders (each raises when its service has no usable model yet)
    def _load_detector(self) -> Any:
        from services.detector.infer import DEFAULT_ONNX, Detector
        from services.detector.main import refine_config, split_config
        from services.detector.settings import DetectorSettings
        from services.runtime.settings import build_settings

        path = self.weights.get("detector")
        if path is None and not DEFAULT_ONNX.exists():
            raise FileNotFoundError(f"no shipped detector weights at {DEFAULT_ONNX}")
        # As the service runs it: the second pass only where its settings turn it on (UAVUGV_DETECTOR_REFINE).
        s = build_settings(DetectorSettings, "detector", {})
        return Detector(
            path, threads=1, refine=refine_config(s), split=split_config(s), tta=s.tta, merge_iou=s.merge_iou
        )

    def _load_heading(self) -> Any:
        from services.heading.core import SHIPPED, HeadingCore, crop_path
        from services.heading.settings import HeadingSettings

        path = self.weights.get("heading")
        if path is None and not SHIPPED.exists():
            raise FileNotFoundError(f"no shipped heading weights at {SHIPPED}")
        # A .pt is a crop model (it reads C1, the shipped box model backs it); a .json names a box model, which then
        # runs alone (`--heading-set crop=true` puts the shipped crop model back in front of it).
        given: dict[str, Any] = {"weights": path}
        if path is not None and path.endswith(".pt"):
            given = {"weights": None, "crop_weights": path}
        elif path is not None:
            given["crop"] = False
        settings = msgspec.convert({**given, **self.heading_settings}, HeadingSettings)
        self._heading_crop = crop_path(settings) is not None
        HeadingCore.from_settings(settings)  # fails here, not mid-trial, when the weights do not load
        return lambda: HeadingCore.from_settings(settings)

    def _load_collision(self) -> Any:
        from services.collision.infer import DEFAULT_WEIGHTS, make_predictor

        path = self.weights.get("collision") or DEFAULT_WEIGHTS
        if not Path(path).exists():
            raise FileNotFoundError(f"no collision weights at {path}")
        return make_predictor(path, backend="onnx", threads=1)  # the service's defaults (torch without the .onnx)

    def _load_landing(self) -> Any:
        from services.landing.infer import DEFAULT_WEIGHTS, make_estimator

        path = Path(self.weights.get("landing") or DEFAULT_WEIGHTS)
        if not path.exists():
            raise FileNotFoundError(f"no landing weights at {path}")
        backend = "onnx" if path.with_suffix(".onnx").exists() else "torch"
        return make_estimator("learned", path, backend=backend, threads=1)

    def reset(self, seed: int = 0) -> None:
        """A new trial: trackers and filters start empty."""
        self._rng = np.random.default_rng([seed, 5])
        if self.sources["heading"] == "model":
            self._heading_core = self._models["heading"]()

    # --- C1: detector → heading, and collision
    def needs_image(self, camera: str) -> bool:
        # A heading model reads C1 too: the crop model its pixels, a box model the mask boxes it was trained on (the
        # projected cuboid is looser; geo-res on it, 10 trials seed 40000: success 0.8, against 1.0 on mask boxes).
        names = ("detector", "heading", "collision") if camera == "c1" else ("landing",)
        return any(self.sources[n] == "model" for n in names)

    def c1(
        self, world: Any, image: np.ndarray | None, boxes: list[Any], seq: int, now: float
    ) -> tuple[HeadingEstimate, CollisionRisk, list[Det]]:
        ugv_boxes = [b for b in boxes if b.kind == "ugv"]
        t0 = time.perf_counter()
        if self.sources["detector"] == "model":
            raw = self._models["detector"]([image])[0]
            dets = [Det((float(r[0]), float(r[1]), float(r[2]), float(r[3])), float(r[4])) for r in raw]
            match_truth(dets, ugv_boxes)
        else:
            dets = [Det(tuple(map(float, b.xyxy)), 1.0, b.name) for b in ugv_boxes]  # type: ignore[arg-type]
        self.det_ms.append((time.perf_counter() - t0) * 1000.0)
        est = self._heading(world, dets, seq, now, image)
        return est, self._collision(world, image, seq), dets

    def _heading(
        self, world: Any, dets: list[Det], seq: int, now: float, image: np.ndarray | None = None
    ) -> HeadingEstimate:
        w, h = world.config.c1.width, world.config.c1.height
        if self.sources["heading"] == "model":
            stamp = int(now * 1e9)  # sim time: the heading filter runs on the stamps, so lockstep stays exact
            msg = Detections(
                header=Header(stamp_ns=stamp, seq=seq, source="detector"),
                frame_seq=seq,
                width=w,
                height=h,
                boxes=[Box(bbox_xyxy_px=d.xyxy, confidence=min(1.0, d.conf)) for d in dets],
            )
            core = self._heading_core
            before = (core.crop_used, core.crop_fallback)
            out = core.update(msg, now, image)
            self.heading_crop_frames[0] += core.crop_used - before[0]
            self.heading_crop_frames[1] += core.crop_fallback - before[1]
            return HeadingEstimate(header=_hdr(seq, "heading", out.valid), frame_seq=seq, targets=out.targets)
        truth = {t.name: t for t in world.truth()}
        targets = []
        for d in dets:
            if d.truth is None or d.truth not in truth:
                continue  # a false positive has no true bearing: truth heading cannot score it
            x1, y1, x2, y2 = d.xyxy
            targets.append(
                HeadingTarget(
                    track_id=int(d.truth[3:]),
                    heading_deg=self._noisy(truth[d.truth].rel_heading_deg),
                    bbox_xyxy_px=d.xyxy,
                    area=min(1.0, (x2 - x1) * (y2 - y1) / (w * h)),
                    at_edge=at_edge(d.xyxy, w, h),
                )
            )
        return HeadingEstimate(header=_hdr(seq, "heading"), frame_seq=seq, targets=targets)

    def _noisy(self, heading_deg: float) -> float:
        if self.heading_noise_deg <= 0:
            return heading_deg
        return max(-180.0, min(180.0, heading_deg + float(self._rng.normal(0.0, self.heading_noise_deg))))

    def _collision(self, world: Any, image: np.ndarray | None, seq: int) -> CollisionRisk:
        if self.sources["collision"] == "model":
            steering, p = self._models["collision"].predict(image)
            return CollisionRisk(header=_hdr(seq, "collision"), frame_seq=seq, probability=p, steering=steering)
        p, steer = truth_collision(world, self.corridor_m, self.corridor_half_m)
        return CollisionRisk(header=_hdr(seq, "collision"), frame_seq=seq, probability=p, steering=steer)

    # --- C2: landing
    def c2(self, world: Any, image: np.ndarray | None, boxes: list[Any], seq: int) -> LandingStatus:
        """`image` None with no boxes: C2 was not rendered because nothing pad-like is within reach of its view."""
        w, h = world.config.c2.width, world.config.c2.height
        if self.sources["landing"] == "model":
            if image is None:
                return LandingStatus(header=_hdr(seq, "landing"), frame_seq=seq, pad_visible=False, confidence=0.0)
            e = self._models["landing"].estimate(image)
            return LandingStatus(
                header=_hdr(seq, "landing"),
                frame_seq=seq,
                pad_visible=e.visible,
                confidence=e.confidence,
                offset_x=e.offset_x,
                offset_y=e.offset_y,
                size=e.size,
            )
        pads = [b for b in boxes if b.kind == "pad" and (b.x2 - b.x1) >= 0.04 * w]
        if not pads:
            return LandingStatus(header=_hdr(seq, "landing"), frame_seq=seq, pad_visible=False, confidence=0.0)
        b = max(pads, key=lambda b: b.pixels)
        ox = ((b.x1 + b.x2) / 2.0 - w / 2.0) / (w / 2.0)
        oy = ((b.y1 + b.y2) / 2.0 - h / 2.0) / (h / 2.0)
        return LandingStatus(
            header=_hdr(seq, "landing"),
            frame_seq=seq,
            pad_visible=True,
            confidence=1.0,
            offset_x=max(-1.0, min(1.0, ox)),
            offset_y=max(-1.0, min(1.0, oy)),
            size=min(1.0, (b.x2 - b.x1) / w),
        )


def truth_collision(world: Any, corridor_m: float, half_m: float) -> tuple[float, float]:
    """(p, steering) from geometry: an obstacle that reaches the UAV's altitude band inside the corridor ahead."""
    s = world.uav
    c, sn = math.cos(s.yaw), math.sin(s.yaw)
    worst: tuple[float, float] | None = None
    for o in world.scene.obstacles:
        dx, dy = o.x - s.x, o.y - s.y
        xb, yb = c * dx + sn * dy, -sn * dx + c * dy  # into the body frame
        r = math.hypot(o.size[0], o.size[1]) / 2.0 if o.kind == "box" else o.size[0]
        if o.size[2] < s.z - 0.2 or xb - r > corridor_m or xb + r < 0.0 or abs(yb) > half_m + r:
            continue
        if worst is None or xb < worst[0]:
            worst = (xb, yb)
    if worst is None:
        return 0.0, 0.0
    return 1.0, (-1.0 if worst[1] > 0 else 1.0)  # obstacle on the left → steer right


@dataclass(frozen=True)
class GeoBox:
    """A truth box from projected geometry (no rendering): what a perfect detector would report, occlusion aside."""

    name: str
    kind: str
    x1: float
    y1: float
    x2: float
    y2: float
    cut_off: bool

    @property
    def xyxy(self) -> tuple[float, float, float, float]:
        return self.x1, self.y1, self.x2, self.y2

    @property
    def pixels(self) -> float:
        return (self.x2 - self.x1) * (self.y2 - self.y1)


def geometric_boxes(world: Any, camera: str) -> list[GeoBox]:
    """Projected extent of every active UGV (C1) or pad (C2), clipped to the image; cut_off when clipped."""
    from services.sim.bodies import HUSKY_HALF_M, HUSKY_TOP_M, PAD_SIZE_M, box_corners
    from services.sim.geometry import focal_px, project

    cam = world.camera_config(camera)
    pose = world.camera_pose(camera)
    out = []
    for t in world.truth():
        yaw = math.radians(t.yaw_deg)
        if camera == "c1":
            pts, kind = box_corners(t.x, t.y, yaw, HUSKY_HALF_M, 0.0, HUSKY_TOP_M + 0.01), "ugv"
        else:
            h = PAD_SIZE_M / 2.0
            pts, kind = box_corners(t.x, t.y, yaw, (h, h), HUSKY_TOP_M, HUSKY_TOP_M + 0.005), "pad"
        if kind == "pad":  # the pad's true centre and width, even when it overflows the view
            depth = float(pose.eye[2]) - (HUSKY_TOP_M + 0.005)
            c = project(np.array([[t.x, t.y, HUSKY_TOP_M + 0.005]]), pose, cam)[0]
            if depth <= 0.0 or np.isnan(c).any() or not (0.0 <= c[0] < cam.width and 0.0 <= c[1] < cam.height):
                continue
            half = PAD_SIZE_M / depth * focal_px(cam) / 2.0
            cx, cy = float(c[0]), float(c[1])
            out.append(GeoBox("pad" + t.name[3:], "pad", cx - half, cy - half, cx + half, cy + half, False))
            continue
        uv = project(pts, pose, cam)
        if np.isnan(uv).any():
            continue  # partly behind the camera
        x1, y1 = float(uv[:, 0].min()), float(uv[:, 1].min())
        x2, y2 = float(uv[:, 0].max()), float(uv[:, 1].max())
        cx1, cy1, cx2, cy2 = max(0.0, x1), max(0.0, y1), min(float(cam.width), x2), min(float(cam.height), y2)
        if cx2 - cx1 < 1.0 or cy2 - cy1 < 1.0:
            continue
        cut = (cx1, cy1, cx2, cy2) != (x1, y1, x2, y2)
        name = t.name if kind == "ugv" else "pad" + t.name[3:]
        out.append(GeoBox(name, kind, cx1, cy1, cx2, cy2, cut))
    return out
