"""The heading service's pair splitter (services/heading/pairs.py) run on the detector's boxes, as an option of
the detector's evaluation: what mAP would be if the detector published split boxes itself. Each box round two
UGVs is replaced by the two, as the heading service sees them.

Why an option and not the default: on the seven unseen sets it moves mAP@0.5 by +0.0009 in the mean (detector
HISTORY.md, thirty-sixth session), far from #4's target, and the heading service splits the boxes it gets itself."""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from services.common.cli import unit_interval

SHIPPED = Path(__file__).resolve().parents[1] / "heading" / "weights" / "heading_pairs.pt"


@dataclass(frozen=True)
class PairsPass:
    weights: Path
    min_score: float = 0.05  # boxes under this are passed through unread: the splitter is for UGVs, not noise
    threshold: float | None = None  # None: the checkpoint's own

    def load(self) -> Any:
        from services.heading.pairs import load_splitter

        if not self.weights.exists():
            raise FileNotFoundError(f"pair splitter {self.weights} not found (train one: uavugv train heading-pairs)")
        splitter = load_splitter(self.weights)
        if self.threshold is not None:
            splitter.threshold = self.threshold
        return splitter

    def record(self) -> dict[str, Any]:
        return {"weights": str(self.weights), "min_score": self.min_score, "threshold": self.threshold}


def add_pairs_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--pairs",
        nargs="?",
        const=str(SHIPPED),
        default=None,
        metavar="WEIGHTS",
        help="run the pair splitter on the boxes (pairs_pass.py); without a value, the shipped one (default: off)",
    )
    p.add_argument("--pairs-min-score", type=unit_interval, default=PairsPass.min_score, help="boxes read from")
    p.add_argument("--pairs-threshold", type=unit_interval, default=None, help="two-UGV probability to split at")


def pairs_pass(a: argparse.Namespace) -> PairsPass | None:
    if a.pairs is None:
        return None
    return PairsPass(Path(a.pairs), a.pairs_min_score, a.pairs_threshold)
