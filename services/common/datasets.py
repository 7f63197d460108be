"""The dataset argument every trainer and evaluator takes: one folder, or several joined as "DIR1,DIR2"."""

from __future__ import annotations

from pathlib import Path


def dataset_roots(root: str | Path) -> list[Path]:
    """The folders named by `root` ("DIR1,DIR2" joins several; blanks between commas are skipped)."""
    roots = [Path(r) for r in str(root).split(",") if r]
    if not roots:
        raise ValueError("no dataset folder given")
    return roots
