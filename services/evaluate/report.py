"""The closed loop's files: a per-trial table (CSV and Markdown) and the worst trial's heading error and state over
time (PNG)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any

STATES = ("search", "align", "approach", "avoid", "land", "landed", "abort", "hover")
COLOURS = ("#dddddd", "#ffe9a8", "#c8f0c8", "#ffc8c8", "#c8d8ff", "#8fb0ff", "#ff8080", "#bbbbbb")
COLUMNS = (
    "seed",
    "ugvs",
    "obstacles",
    "outcome",
    "success",
    "approach_frames",
    "share_ok",
    "mae_deg",
    "max_deg",
    "time_s",
    "landing_offset_m",
    "collision",
)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return "" if math.isnan(v) else f"{v:.3f}"
    return str(v)


def write_report(
    out: Path, trials: list[Any], worst: Any | None, summary: dict[str, Any], plot: bool = True
) -> dict[str, str]:
    out.mkdir(parents=True, exist_ok=True)
    files = {"csv": str(out / "summary.csv"), "md": str(out / "summary.md"), "json": str(out / "summary.json")}
    with open(files["csv"], "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for t in trials:
            w.writerow([_fmt(getattr(t, c)) for c in COLUMNS])
    lines = [f"# Closed loop: {summary['trials']} trials", ""]
    for k in (
        "success_rate",
        "landing_success_rate",
        "alignment_mae_deg",
        "alignment_max_deg",
        "collisions",
        "frame_to_command_ms_p50",
        "inputs",
    ):
        lines.append(f"- {k}: {summary[k]}")
    lines += ["", "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_fmt(getattr(t, c)) for c in COLUMNS) + " |" for t in trials]
    if summary.get("replay"):
        lines += ["", "## Failed trials, each alone (same world, same flags)", ""]
        lines += [f"- {seed}: `{cmd}`" for seed, cmd in summary["replay"].items()]
    Path(files["md"]).write_text("\n".join(lines) + "\n")
    Path(files["json"]).write_text(json.dumps(summary, indent=1, default=str) + "\n")
    if plot and worst is not None:
        files["plot"] = str(out / "worst_trial.png")
        plot_trial(worst, Path(files["plot"]))
    return files


def plot_trial(trial: Any, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    tr = trial.trace
    t = tr["t"]
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 6), sharex=True, height_ratios=(2, 1))
    dt = t[1] - t[0] if len(t) > 1 else 0.1
    for i, s in enumerate(trial.states):  # state as background bands
        c = COLOURS[STATES.index(s)] if s in STATES else "white"
        for a in (ax, ax2):
            a.axvspan(t[i], t[i] + dt, color=c, lw=0)
    ax.plot(t, tr["err_true"], "k-", lw=1.2, label="true heading error (target)")
    ax.plot(t, tr["err_pred"], "b--", lw=1.0, label="predicted heading (controller input)")
    ax.axhline(1.0, color="r", lw=0.6, ls=":")
    ax.axhline(-1.0, color="r", lw=0.6, ls=":")
    ax.set_ylabel("heading error (deg)")
    ax.set_title(f"worst trial: seed {trial.seed}, {trial.outcome}, {trial.ugvs} UGV, {trial.obstacles} obstacles")
    handles = [Patch(color=c, label=s) for s, c in zip(STATES, COLOURS, strict=True) if s in set(trial.states)]
    ax.legend(handles=ax.get_legend_handles_labels()[0] + handles, fontsize=7, loc="upper right", ncol=2)
    ax2.plot(t, tr["dist"], "g-", label="distance to target (m)")
    ax2.plot(t, tr["z"], "m-", label="UAV altitude (m)")
    ax2.set_xlabel("time (s)")
    ax2.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
