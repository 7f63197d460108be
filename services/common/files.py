"""Files written whole or not at all."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def write_whole(path: Path, write: Callable[[Path], object]) -> Path:
    """`write(tmp)` writes a temp file beside `path`, which is then renamed over it: a reader (another training
    sharing a cache, a service loading a checkpoint) sees the old file or the new one, never half of one. The
    temp name holds the process id, so two writers of one path never share a temp file, and keeps the suffix
    (np.save would add `.npy` to a name without it)."""
    path = Path(path)
    tmp = path.with_name(f"{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a failed or interrupted write leaves the old file and no litter
        raise
    return path
