"""One checkpoint format for every trained model: weights + model config + train config + metrics.

Only plain containers and tensors go in, so `torch.load(weights_only=True)` can read it back safely and the
model is rebuilt from the checkpoint alone.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from services.common.files import write_whole

FORMAT = 1


def save_checkpoint(
    path: str | Path,
    kind: str,
    state_dict: dict[str, torch.Tensor],
    model_config: dict[str, Any],
    train_config: dict[str, Any],
    metrics: dict[str, Any],
) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    blob = {
        "format": FORMAT,
        "kind": kind,
        "state_dict": {k: v.detach().cpu().clone() for k, v in state_dict.items()},
        "model_config": model_config,
        "train_config": train_config,
        "metrics": metrics,
    }
    write_whole(path, lambda tmp: torch.save(blob, tmp))  # a service may load it while it is written
    return path


def load_checkpoint(path: str | Path, kind: str) -> dict[str, Any]:
    blob: dict[str, Any] = torch.load(Path(path), map_location="cpu", weights_only=True)
    if blob.get("kind") != kind:
        raise ValueError(f"{path}: a {blob.get('kind')!r} checkpoint, expected {kind!r}")
    if blob.get("format") != FORMAT:
        raise ValueError(f"{path}: checkpoint format {blob.get('format')!r}, this code reads {FORMAT}")
    return blob
