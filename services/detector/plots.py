"""Per-epoch results: the CSV and the training-curve figure: box and objectness losses and val mAP per epoch (the paper's loss-curve plot)."""

from __future__ import annotations

import csv
from pathlib import Path


def plot_results(rows: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [r["epoch"] + 1 for r in rows]
    fig, ax = plt.subplots(1, 3, figsize=(12, 3.2))
    for a, key, title in ((ax[0], "box", "box loss (CIoU)"), (ax[1], "obj", "objectness loss")):
        a.plot(ep, [r[key] for r in rows], marker=".")
        a.set_title(title)
        a.set_xlabel("epoch")
    ax[2].plot(ep, [r["map50"] for r in rows], marker=".", label="mAP@0.5")
    ax[2].plot(ep, [r["map50_95"] for r in rows], marker=".", label="mAP@0.5:0.95")
    ax[2].set_title("val mAP")
    ax[2].set_xlabel("epoch")
    ax[2].set_ylim(0, 1)
    ax[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_csv(rows: list[dict[str, float]], path: Path) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
