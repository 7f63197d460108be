"""Several pair splitters averaged as one: `uavugv build heading-pairs-ensemble --members A.pt,B.pt --out DIR`.

Why: splitters trained alike but for their data disagree box by box on the pairs that decide a set's max error
(tune 68 frame 201: 0.97 for two with p3, 0.12 with p4a, which finds more of its held-back boxes of two overall;
heading HISTORY.md, thirty-ninth session), the kind of error a mean of members averages out. The mean is one
network (the members' logits and part offsets averaged), so the service, `eval heading[-sets]` and `eval
detector --pairs` load it as they load one splitter (`load_splitter`, the same `heading_pairs.pt` name), with one
ONNX Runtime call per frame.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

from services.heading.crop import export_onnx
from services.heading.ensemble import member_paths
from services.heading.pairs import PAD, SIZE, THRESHOLD, read_checkpoint, rebuild


def mean_net(nets: list[Any]) -> Any:
    import torch
    from torch import nn

    class PairsMean(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.members = nn.ModuleList(nets)

        def forward(self, img: torch.Tensor, box: torch.Tensor) -> torch.Tensor:
            return torch.stack([net(img, box) for net in self.members]).mean(0)

    return PairsMean()


def from_records(records: list[dict[str, Any]]) -> Any:
    """The mean network of members saved as {"state", "width"}."""
    return mean_net([rebuild(record) for record in records])


def save_pairs_ensemble(paths: list[Path], out: Path) -> dict[str, Any]:
    """A splitter checkpoint holding its members (`ensemble`), its ONNX export beside it, and what it was made of."""
    import torch

    if len(paths) < 2:
        raise ValueError("an ensemble needs at least two members")
    records, sources = [], []
    for path in paths:
        ckpt = read_checkpoint(path)
        if "ensemble" in ckpt:
            raise ValueError(f"{path} is itself an ensemble: list its members instead")
        if (ckpt["size"], ckpt["pad"]) != (SIZE, PAD):
            raise ValueError(f"{path}: crops of {ckpt['size']} px, pad {ckpt['pad']}; this build cuts {SIZE}, {PAD}")
        records.append({"state": ckpt["state"], "width": int(ckpt["width"])})
        sources.append({"path": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()})
    out.parent.mkdir(parents=True, exist_ok=True)
    summary = {"members": sources}
    ckpt = {"kind": "heading_pairs", "ensemble": records, "width": records[0]["width"], "size": SIZE, "pad": PAD,
            "threshold": THRESHOLD, "metrics": summary}  # fmt: skip
    torch.save(ckpt, str(out))
    export_onnx(from_records(records), out.with_suffix(".onnx"), 4, SIZE, output="out")
    summary["bytes"] = out.stat().st_size + out.with_suffix(".onnx").stat().st_size
    return summary


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="uavugv build heading-pairs-ensemble", description=__doc__)
    p.add_argument("--members", required=True, help="splitter checkpoints (heading_pairs.pt), comma-separated")
    p.add_argument("--out", required=True, help="folder for heading_pairs.pt / .onnx / ensemble.json")
    args = p.parse_args(argv)
    paths = member_paths(args.members)
    out = Path(args.out) / "heading_pairs.pt"
    try:
        summary = save_pairs_ensemble(paths, out)
    except ValueError as e:
        raise SystemExit(f"cannot combine {args.members}: {e}") from e
    summary["out"] = str(out)
    (out.parent / "ensemble.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
