"""Dataset tasks: what `uavugv dataset generate --task NAME` renders and labels per frame.

A task is a class with
- `name`, `camera` ("c1" | "c2"), `columns` (its frames.csv columns after frame, split, image, width, height);
- `world_config(base: WorldConfig) -> WorldConfig` (adjust the world the generator builds, or return base);
- `sample(world, rng, index)` returning `(image, row)` or a `Sample` (several rows, YOLO labels);
- optionally `setup(seed, frames)` (called once per worker before the first sample), `group(index) -> int`
  (frames of one group share a split, e.g. one driving episode; default: the frame itself) and
  `dataset_yaml(out_dir, config: WorldConfig) -> str` (default: a YOLO yaml with no classes).
`rng` is seeded from (dataset seed, frame index) and the generator hands frames out in whole groups, so a dataset
depends only on its seed and options, never on the worker count. Register a task with one line in TASKS.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

TASKS: dict[str, str] = {
    "detection": "services.sim.tasks.detection:DetectionTask",
    "collision": "services.sim.tasks.collision:CollisionTask",
    "landing": "services.sim.tasks.landing:LandingTask",
}


@dataclass
class Sample:
    image: NDArray[np.uint8]
    rows: list[dict[str, Any]] = field(default_factory=list)  # frames.csv rows of this frame (0..n)
    yolo: list[tuple[int, float, float, float, float]] | None = None  # class cx cy w h (normalised) or no labels


def as_sample(out: Any) -> Sample:
    if isinstance(out, Sample):
        return out
    image, row = out
    return Sample(image=image, rows=[row])


def load_task(name: str) -> Any:
    if name not in TASKS:
        raise KeyError(f"unknown task {name!r}; known tasks: {', '.join(sorted(TASKS))}")
    mod, cls = TASKS[name].split(":")
    return getattr(importlib.import_module(mod), cls)()
