"""`uavugv export detector`: turn a training checkpoint into the shipped pair — `detector.pt` (the EMA weights
in float16 + model/train config + metrics, kind `detector`) and `detector.onnx` at the chosen input size."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from services.common.checkpoint import load_checkpoint, save_checkpoint
from services.detector.infer import WEIGHTS_DIR, export_onnx
from services.detector.infer import load_checkpoint as load_model


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="uavugv export detector", description=__doc__.split("\n\n")[0])
    p.add_argument("--weights", required=True, help="a training checkpoint, e.g. RUN/best.pt")
    p.add_argument("--imgsz", type=int, default=None, help="ONNX input size (default: the training imgsz)")
    p.add_argument("--out", default=str(WEIGHTS_DIR))
    a = p.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    blob = load_checkpoint(a.weights, "detector")
    imgsz = a.imgsz or int(blob["train_config"]["imgsz"])
    tcfg = {**blob["train_config"], "imgsz": imgsz, "trained_imgsz": blob["train_config"]["imgsz"]}
    half = {k: v.half() if v.is_floating_point() else v for k, v in blob["state_dict"].items()}
    save_checkpoint(out / "detector.pt", "detector", half, blob["model_config"], tcfg, blob["metrics"])
    model, _ = load_model(out / "detector.pt")
    export_onnx(model, imgsz, out / "detector.onnx", {"metrics": blob["metrics"]})
    print(json.dumps({"pt": str(out / "detector.pt"), "onnx": str(out / "detector.onnx"), "imgsz": imgsz}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
