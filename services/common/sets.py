"""What the two many-sets reports (`eval heading-sets`, `eval detector-sets`) share: an earlier report's sets
matched to this one's by folder name."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any


def compare_sets(
    sets: list[dict[str, Any]], old_sets: list[dict[str, Any]], pick: Callable[[dict[str, Any]], dict[str, Any]]
) -> tuple[dict[str, Any], bool]:
    """Each set both reports hold (by folder name): `pick`'s figures now and before, and how many of those sets
    met every target in each; True when the two reports hold the same sets (so pooled figures compare too)."""
    now = {Path(s["data"]).name: s for s in sets}
    before = {Path(s["data"]).name: s for s in old_sets}
    both = [n for n in now if n in before]
    out = {
        "sets": {n: {"now": pick(now[n]), "before": pick(before[n])} for n in both},
        "sets_meeting_all": {
            "now": sum(now[n]["all_met"] for n in both),
            "before": sum(before[n]["all_met"] for n in both),
        },
    }
    return out, len(both) == len(now) == len(before)
