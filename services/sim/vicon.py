"""Reading a VICON-style CSV export: per-subject translation (mm) and rotation per frame, to metres and quaternions.

Two shapes are accepted:
- flat: one header row `Frame[,Time],<Subject>:TX,<Subject>:TY,<Subject>:TZ,<Subject>:RX,...` (rotation as RX RY
  RZ Euler XYZ angles, or QX QY QZ QW);
- Tracker/Nexus: optional preamble rows (e.g. `Objects`, the rate), a row naming each subject above its first
  column, a row `Frame,Sub Frame,RX,RY,RZ,TX,TY,TZ,...`, an optional units row, then data.
Times come from a `Time` column (s) or from Frame / rate. Empty cells (a subject lost by the cameras) make that
subject's sample missing; anything else that is not a number is an error naming the file and line.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


class IngestError(ValueError):
    """A malformed input; the message names the file and line."""


@dataclass
class Track:
    """One subject's samples: times (s), positions (m, (N, 3)), quaternions xyzw ((N, 4)); NaN rows = lost."""

    times: np.ndarray
    pos: np.ndarray
    quat: np.ndarray

    def nearest(self, t: float) -> tuple[int, float]:
        """Index of the sample nearest to t and |dt| (inf when none)."""
        if self.times.size == 0:
            return -1, math.inf
        i = int(np.clip(np.searchsorted(self.times, t), 1, self.times.size - 1)) if self.times.size > 1 else 0
        if self.times.size > 1 and abs(self.times[i - 1] - t) <= abs(self.times[i] - t):
            i -= 1
        return i, abs(float(self.times[i]) - t)


@dataclass
class Mocap:
    rate_hz: float
    tracks: dict[str, Track] = field(default_factory=dict)


def euler_xyz_to_quat(rx: float, ry: float, rz: float) -> tuple[float, float, float, float]:
    """Rotation R = Rz(rz) Ry(ry) Rx(rx) (fixed-axis XYZ, VICON's 'Euler XYZ'), as xyzw."""
    cx, sx = math.cos(rx / 2), math.sin(rx / 2)
    cy, sy = math.cos(ry / 2), math.sin(ry / 2)
    cz, sz = math.cos(rz / 2), math.sin(rz / 2)
    return (sx * cy * cz - cx * sy * sz, cx * sy * cz + sx * cy * sz, cx * cy * sz - sx * sy * cz,
            cx * cy * cz + sx * sy * sz)  # fmt: skip


def _num(text: str, path: Path, line: int, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise IngestError(f"{path}:{line}: {what} is not a number: {text!r}") from None
    if not math.isfinite(v):
        raise IngestError(f"{path}:{line}: {what} is not finite: {text!r}")
    return v


def _columns(rows: list[tuple[int, list[str]]], path: Path) -> tuple[int, dict[str, dict[str, int]], int | None]:
    """Find the header: returns (index of the first data row, subject -> {TX: col, ...}, time column)."""
    for k, (line, row) in enumerate(rows):
        cells = [c.strip() for c in row]
        if not cells or cells[0].lower() != "frame":
            continue
        subjects: dict[str, dict[str, int]] = {}
        time_col = next((j for j, c in enumerate(cells) if c.lower() in ("time", "time (s)", "time_s")), None)
        if any(":" in c for c in cells):  # flat
            for j, c in enumerate(cells):
                if ":" in c:
                    name, _, axis = c.rpartition(":")
                    subjects.setdefault(name.strip(), {})[axis.strip().upper()] = j
        else:  # names in the row above, each over its subject's first column
            if k == 0:
                raise IngestError(f"{path}:{line}: no subject-name row above the column header")
            names = [c.strip() for c in rows[k - 1][1]]
            current = ""
            for j, c in enumerate(cells):
                if j < len(names) and names[j]:
                    current = names[j].split(":")[-1]
                if current and c.upper() in ("TX", "TY", "TZ", "RX", "RY", "RZ", "QX", "QY", "QZ", "QW"):
                    subjects.setdefault(current, {})[c.upper()] = j
        start = k + 1
        if start < len(rows) and rows[start][1] and not rows[start][1][0].strip().lstrip("-").isdigit():
            start += 1  # a units row
        for name, cols in subjects.items():
            if not {"TX", "TY", "TZ"} <= set(cols):
                raise IngestError(f"{path}:{line}: subject {name!r} lacks TX/TY/TZ columns")
        return start, subjects, time_col
    raise IngestError(f"{path}: no header row starting with 'Frame' found")


def read_vicon(path: str | Path, rate_hz: float = 100.0, rotation: str = "euler_deg") -> Mocap:
    """rotation: 'euler_deg' | 'euler_rad' (RX RY RZ) or 'quat' (QX QY QZ QW)."""
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            rows = [(i + 1, r) for i, r in enumerate(csv.reader(fh))]
    except (OSError, UnicodeDecodeError) as exc:
        raise IngestError(f"{path}: cannot read: {exc}") from None
    start, subjects, time_col = _columns(rows, path)
    if rows and rows[0][1] and len(rows) > 1 and rows[0][1][0].strip().lower() in ("objects", "trajectories"):
        rate_hz = _num(rows[1][1][0], path, rows[1][0], "rate") if rows[1][1] and rows[1][1][0].strip() else rate_hz
    width = max(max(c.values()) for c in subjects.values()) + 1
    data: dict[str, list[tuple[float, list[float], tuple[float, float, float, float]]]] = {s: [] for s in subjects}
    scale = math.pi / 180.0 if rotation == "euler_deg" else 1.0
    for line, row in rows[start:]:
        if not any(c.strip() for c in row):
            continue
        if len(row) < width:
            raise IngestError(f"{path}:{line}: expected at least {width} columns, got {len(row)}")
        frame = _num(row[0], path, line, "Frame")
        t = _num(row[time_col], path, line, "Time") if time_col is not None else frame / rate_hz
        for name, cols in subjects.items():
            cells = {a: row[j].strip() for a, j in cols.items()}
            if cells["TX"] == "" or cells["TY"] == "" or cells["TZ"] == "":
                continue  # subject not seen in this frame
            p = [_num(cells[a], path, line, f"{name}:{a}") / 1000.0 for a in ("TX", "TY", "TZ")]
            if rotation == "quat":
                q = tuple(_num(cells.get(a, ""), path, line, f"{name}:{a}") for a in ("QX", "QY", "QZ", "QW"))
            else:
                r = [_num(cells.get(a, "0") or "0", path, line, f"{name}:{a}") * scale for a in ("RX", "RY", "RZ")]
                q = euler_xyz_to_quat(*r)
            data[name].append((t, p, q))  # type: ignore[arg-type]
    out = Mocap(rate_hz=rate_hz)
    for name, samples in data.items():
        samples.sort(key=lambda s: s[0])
        out.tracks[name] = Track(np.array([s[0] for s in samples], float),
                                 np.array([s[1] for s in samples], float).reshape(-1, 3),
                                 np.array([s[2] for s in samples], float).reshape(-1, 4))  # fmt: skip
    return out
