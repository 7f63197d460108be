"""Several crop models averaged as one network: `uavugv build heading-ensemble --members A.pt,B.pt --out DIR`.

Two crop models trained alike but for the seed or a set of data err differently on the partly hidden UGVs, and
their mean has lower MAE and RMSE than either (heading card). `EnsembleNet` holds the members' networks and
their own input and output scalings, so the mean is one network: one ONNX Runtime call per frame, and the
service, `eval heading` and the closed loop load it as they load one crop model (`load_crop`, the same
`heading_crop.pt` name). The members must cut their crops alike (size, context, border handling) and read the
boxes alike (no box refiner), since the ensemble cuts each crop once.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from services.heading.crop import CropModel, export_onnx, net_record, onnx_session, rebuild
from services.heading.features import FEATURE_SETS, Normaliser

CUT = ("features", "size", "pad", "edge")  # what every member must share


def ensemble_net(nets: list[Any], norms: list[Normaliser]) -> Any:
    """The members' mean heading in degrees, from raw box features: each member standardises its own input and
    scales its own output back, as CropModel does around one network."""
    import torch
    from torch import nn

    class EnsembleNet(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.members = nn.ModuleList(nets)
            self.register_buffer("mean", torch.tensor(np.stack([n.mean for n in norms]), dtype=torch.float32))
            self.register_buffer("std", torch.tensor(np.stack([n.std for n in norms]), dtype=torch.float32))
            self.register_buffer("y_mean", torch.tensor([n.y_mean for n in norms], dtype=torch.float32))
            self.register_buffer("y_std", torch.tensor([n.y_std for n in norms], dtype=torch.float32))

        def forward(self, img: torch.Tensor, box: torch.Tensor) -> torch.Tensor:
            outs = [
                net(img, (box - self.mean[k]) / self.std[k]) * self.y_std[k] + self.y_mean[k]
                for k, net in enumerate(self.members)
            ]
            return torch.stack(outs).mean(0)

    return EnsembleNet()


def combine(members: list[CropModel]) -> CropModel:
    """One CropModel whose network is the members' mean (its own scaling is the identity)."""
    if len(members) < 2:
        raise ValueError("an ensemble needs at least two members")
    if any(network_count(m) > 1 for m in members):
        raise ValueError("a member is itself an ensemble: list its members instead")
    first = members[0]
    for m in members[1:]:
        for key in CUT:
            if getattr(m, key) != getattr(first, key):
                raise ValueError(f"members differ in {key}: {getattr(first, key)!r} and {getattr(m, key)!r}")
    if any(m.refiner is not None for m in members):
        raise ValueError("a member reads its boxes through a refiner: the ensemble cuts one crop per box for all")
    n_box = len(FEATURE_SETS[first.features])
    net = ensemble_net([m.net for m in members], [m.norm for m in members])
    return CropModel(
        net, Normaliser.identity(n_box), first.features, first.camera, None, first.edge, first.pad, first.size
    )


def network_count(model: CropModel) -> int:
    """How many crop networks a model averages: 1 for one crop model (EnsembleNet holds `members`)."""
    members = getattr(model.net, "members", None)
    return 1 if members is None else len(members)


def member_record(model: CropModel) -> dict[str, Any]:
    return net_record(model, int(model.net.conv[2].out_channels))  # conv[2]: the layer `build` gives `width`


def save_ensemble(members: list[CropModel], path: Path, sources: list[dict[str, Any]]) -> Path:
    """A crop checkpoint that holds its members (`ensemble`), and its ONNX export beside it."""
    import torch

    model = combine(members)
    first = members[0]
    ckpt = {"ensemble": [member_record(m) for m in members], "sources": sources}
    ckpt.update({key: getattr(first, key) for key in CUT})
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(ckpt, str(path))
    export_onnx(model.net, path.with_suffix(".onnx"), len(FEATURE_SETS[first.features]), first.size)
    return path


def load_ensemble(ckpt: dict[str, Any], path: Path, camera: Any, backend: str) -> CropModel:
    """The CropModel of a checkpoint written by save_ensemble (load_crop calls this when it finds `ensemble`)."""
    members = []
    for record in ckpt["ensemble"]:
        net, norm = rebuild(record, ckpt["features"])
        members.append(CropModel(net, norm, ckpt["features"], camera, None, ckpt["edge"], ckpt["pad"], ckpt["size"]))
    model = combine(members)
    model.session = onnx_session(path, backend)
    return model


def member_paths(text: str) -> list[Path]:
    """`--members A,B,...` -> the paths, every one there (else SystemExit naming the missing ones)."""
    paths = [Path(m) for m in text.split(",") if m]
    missing = [str(m) for m in paths if not m.exists()]
    if missing:
        raise SystemExit(f"no such checkpoint: {', '.join(missing)}")
    return paths


def main(argv: list[str] | None = None) -> int:
    from services.heading.crop import load_crop

    p = argparse.ArgumentParser(prog="uavugv build heading-ensemble", description=__doc__)
    p.add_argument("--members", required=True, help="crop checkpoints (heading_crop.pt), comma-separated")
    p.add_argument("--out", required=True, help="folder for heading_crop.pt / .onnx / ensemble.json")
    args = p.parse_args(argv)
    paths = member_paths(args.members)
    try:
        members = [load_crop(m, None, backend="torch") for m in paths]
        sources = [{"path": str(m), "sha256": hashlib.sha256(m.read_bytes()).hexdigest()} for m in paths]
        out = save_ensemble(members, Path(args.out) / "heading_crop.pt", sources)
    except ValueError as e:
        raise SystemExit(f"cannot combine {args.members}: {e}") from e
    summary = {
        "out": str(out),
        "members": sources,
        "bytes": out.stat().st_size + out.with_suffix(".onnx").stat().st_size,
    }
    (out.parent / "ensemble.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
