"""`uavugv dataset make`: generate the named sets of `recipes.toml` (or every set with a tag) that are not there yet.

Each set is one `uavugv dataset generate` process, `--jobs` of them at a time, the cores shared among them as
workers (one each at the default two jobs on two cores; both for the one set of `--jobs 1`, which then draws in
about 0.6 of one worker's time), so a batch of small sets keeps every core busy. A set counts as made when its
meta.json matches the recipe (seed, frames, task, every world option); a folder left by an interrupted run
(frames.csv, no meta.json) is made again, and a folder holding another set is an error unless `--force`, since
silently mixing two sets would corrupt every figure read off it.
Several `dataset make` at once share the work: each holds a lock on a set while it makes it (the generating process
holds it too, so a make stopped midway does not free a set still being written), one that finds a set locked goes
on with the others and comes back to it, and a set another process finished meanwhile is not made again.
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import shlex
import subprocess
import sys
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
from tqdm import tqdm

RECIPES = Path(__file__).with_name("recipes.toml")
POLL_S = 2.0


@dataclass(frozen=True)
class Recipe:
    name: str
    args: list[str]
    tags: list[str] = field(default_factory=list)

    @property
    def frames(self) -> int:
        return int(self.args[self.args.index("--frames") + 1])


def load(path: Path = RECIPES) -> dict[str, Recipe]:
    """Every recipe in the file, checked: the options must parse as `dataset generate`'s and may not name a folder."""
    from services.sim import dataset

    raw = tomllib.loads(path.read_text())
    out: dict[str, Recipe] = {}
    for name, entry in raw.items():
        if not isinstance(entry, dict) or not isinstance(entry.get("args"), str):
            raise ValueError(f"{path}: [{name}] needs args: dataset generate's options, as one string")
        args = shlex.split(entry["args"])
        if any(a in ("--out", "--workers", "--force") or a.startswith("--out=") for a in args):
            raise ValueError(f"{path}: [{name}] args may not set --out, --workers or --force (make sets them)")
        try:
            dataset.parser().parse_args(["--out", "x", *args])
        except SystemExit:
            raise ValueError(f"{path}: [{name}] args do not parse: {entry['args']}") from None
        out[name] = Recipe(name, args, list(entry.get("tags", [])))
    return out


def select(recipes: dict[str, Recipe], wanted: list[str]) -> list[Recipe]:
    """Names and @tags, in the order given, each set once; an unknown one is an error naming what exists."""
    chosen: dict[str, Recipe] = {}
    for w in wanted:
        if w.startswith("@"):
            hits = [r for r in recipes.values() if w[1:] in r.tags]
            if not hits:
                tags = sorted({t for r in recipes.values() for t in r.tags})
                raise ValueError(f"no set has the tag {w[1:]!r}; tags: {', '.join(tags)}")
        elif w in recipes:
            hits = [recipes[w]]
        else:
            raise ValueError(f"no recipe named {w!r}; `uavugv dataset make --list` shows them")
        for r in hits:
            chosen.setdefault(r.name, r)
    return list(chosen.values())


def expected_meta(recipe: Recipe) -> dict[str, Any]:
    """The parts of meta.json a recipe fixes, as `generate` writes them (through JSON, so tuples are lists)."""
    from services.sim import dataset

    a = dataset.parser().parse_args(["--out", "x", *recipe.args])
    cfg = dataset.build_config(a)
    meta = {"task": a.task, "frames": a.frames, "seed": a.seed, "config": msgspec.to_builtins(cfg)}
    return dict(json.loads(json.dumps(meta)))


def state(recipe: Recipe, root: Path) -> str:
    """'made', 'missing', 'partial' (an interrupted run) or 'differs' (another set is in the folder)."""
    folder = root / recipe.name
    meta_path = folder / "meta.json"
    if not meta_path.exists():
        return "partial" if (folder / "frames.csv").exists() else "missing"
    meta = json.loads(meta_path.read_text())
    want = expected_meta(recipe)
    if isinstance(meta.get("config"), dict):
        meta["config"] = {**_added_since(meta["config"]), **meta["config"]}
    return "made" if all(meta.get(k) == v for k, v in want.items()) else "differs"


def _added_since(config: dict[str, Any]) -> dict[str, Any]:
    """World options a set's meta.json predates, at their defaults: a set drawn before an option existed is the
    set the option's default draws (each new scene option leaves the old draws alone at its default)."""
    from services.sim.config import WorldConfig

    defaults = json.loads(json.dumps(msgspec.to_builtins(WorldConfig())))
    return {k: v for k, v in defaults.items() if k not in config}


CARDS_RENDERER = "egl"  # what drew every set the model cards report (meta.json); tiny draws other pixels


def renderer(recipe: Recipe, root: Path) -> str | None:
    """The renderer that drew a made set (meta.json), None when there is no set or it does not say."""
    meta_path = root / recipe.name / "meta.json"
    if not meta_path.exists():
        return None
    value = json.loads(meta_path.read_text()).get("renderer")
    return str(value) if value else None


def resolve_sets(spec: str, root: Path) -> list[Path]:
    """Comma-separated folders, recipe names and @tags -> folders (recipes' under `root`), in order, once each."""
    recipes = load()
    out: list[Path] = []
    for item in (s.strip() for s in spec.split(",") if s.strip()):
        if item.startswith("@") or (item in recipes and not Path(item).exists()):
            for r in select(recipes, [item]):
                if state(r, root) != "made":
                    raise ValueError(f"{root / r.name} is not made yet: uavugv dataset make {r.name} --root {root}")
                out.append(root / r.name)
        elif (Path(item) / "frames.csv").exists():
            out.append(Path(item))
        else:
            raise ValueError(f"{item}: no frames.csv there, and no recipe or @tag of that name")
    return list(dict.fromkeys(out))


def _images(folder: Path) -> int:
    n = 0
    for split in ("train", "val", "test"):
        d = folder / "images" / split
        if d.is_dir():
            n += sum(1 for _ in os.scandir(d))
    return n


def make(todo: list[Recipe], root: Path, jobs: int, progress: bool = True, workers: int = 1) -> list[str]:
    """Generate `todo` under `root`, `jobs` processes at a time with `workers` each (a set's pixels do not depend
    on its worker count); returns the names that failed."""
    root.mkdir(parents=True, exist_ok=True)
    queue = list(todo)
    running: dict[str, tuple[Recipe, subprocess.Popen[bytes], Path, float, Any]] = {}
    done_frames, failed = 0, []
    total = sum(r.frames for r in todo)
    bar = tqdm(total=total, desc="dataset make", unit="frame", disable=not progress, file=sys.stderr)
    while queue or running:
        busy: list[Recipe] = []  # locked by another `dataset make`: tried again after the others
        while queue and len(running) < jobs:
            r = queue.pop(0)
            lock = take_lock(root, r.name)
            if lock is None:
                busy.append(r)
                continue
            if state(r, root) == "made":  # another process finished it while this one waited
                lock.close()
                done_frames += r.frames
                tqdm.write(f"{r.name}: made meanwhile by another process", file=sys.stderr)
                continue
            folder = root / r.name
            log = root / f"{r.name}.log"
            cmd = [sys.executable, "-m", "services.cli", "dataset", "generate", "--out", str(folder), *r.args]
            cmd += ["--workers", str(workers), "--quiet", "--force"]
            with log.open("wb") as f:
                proc = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT, pass_fds=(lock.fileno(),))
            running[r.name] = (r, proc, log, time.monotonic(), lock)
            tqdm.write(f"start {r.name}: {r.frames} frames, log {log}", file=sys.stderr)
        queue += busy
        time.sleep(POLL_S)
        for name, (r, proc, log, t0, lock) in list(running.items()):
            if proc.poll() is None:
                continue
            lock.close()
            del running[name]
            frames = r.frames
            done_frames += frames
            if proc.returncode == 0:
                log.unlink(missing_ok=True)
                rate = frames / max(time.monotonic() - t0, 1e-9)
                tqdm.write(f"made {name}: {frames} frames, {rate:.1f} frames/s", file=sys.stderr)
            else:
                failed.append(name)
                tail = log.read_text(errors="replace").strip().splitlines()[-5:]
                tqdm.write(f"FAILED {name} (exit {proc.returncode}); the end of {log}:", file=sys.stderr)
                for line in tail:
                    tqdm.write(f"    {line}", file=sys.stderr)
        bar.n = done_frames + sum(_images(root / n) for n in running)
        bar.refresh()
    bar.close()
    return failed


def take_lock(root: Path, name: str) -> Any:
    """An exclusive lock on making set `name` under `root` (an open file; closing it frees the lock), or None when
    another process holds it."""
    f = (root / f".{name}.lock").open("w")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.close()
        return None
    return f


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="uavugv dataset make", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("sets", nargs="*", metavar="NAME|@TAG", help="recipe names or @tags (e.g. @heading-heldout)")
    p.add_argument("--root", default="data", help="where the set folders go (default: data)")
    p.add_argument("--recipes", default=str(RECIPES), help="the recipe file (default: the committed one)")
    p.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="sets made at once")
    p.add_argument("--list", action="store_true", help="show the chosen sets (all without names) and their state")
    p.add_argument("--force", action="store_true", help="remake sets whose folder holds a different set")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: list[str] | None = None) -> int:
    a = parser().parse_args(argv)
    root = Path(a.root)
    try:
        recipes = load(Path(a.recipes))
        chosen = select(recipes, a.sets) if a.sets else list(recipes.values()) if a.list else []
    except (ValueError, OSError, tomllib.TOMLDecodeError) as exc:
        print(f"uavugv dataset make: {exc}", file=sys.stderr)
        return 2
    if not chosen:
        print("name the sets to make (NAME or @TAG); `--list` shows them", file=sys.stderr)
        return 2
    states = {r.name: state(r, root) for r in chosen}
    if a.list:
        for r in chosen:
            drawn = renderer(r, root) or "-"
            print(f"{r.name:<24} {states[r.name]:<8} {drawn:<5} {','.join(r.tags):<20} {' '.join(r.args)}")
        return 0
    clash = [n for n, s in states.items() if s == "differs"]
    if clash and not a.force:
        print(f"these folders under {root} hold other sets (meta.json differs from the recipe): "
              f"{', '.join(clash)}; pass --force to remake them", file=sys.stderr)  # fmt: skip
        return 2
    todo = [r for r in chosen if states[r.name] != "made"]
    if a.jobs < 1:
        print("--jobs must be at least 1", file=sys.stderr)
        return 2
    workers = max(1, (os.cpu_count() or 1) // a.jobs)
    print(f"{len(chosen) - len(todo)} of {len(chosen)} sets already made; making {len(todo)} "
          f"({sum(r.frames for r in todo)} frames, {a.jobs} at a time, {workers} worker(s) each)", file=sys.stderr)  # fmt: skip
    failed = make(todo, root, a.jobs, progress=not a.quiet, workers=workers)
    made = [r.name for r in todo if r.name not in failed]
    other = [r.name for r in chosen if renderer(r, root) not in (None, CARDS_RENDERER)]
    if other:  # the sets are right by their recipe, but the cards' figures come from another renderer's pixels
        print(f"note: {', '.join(other)} drawn without {CARDS_RENDERER} (no EGL here?); the model cards' sets were "
              f"drawn with {CARDS_RENDERER}, so figures on these will differ from the cards'", file=sys.stderr)  # fmt: skip
    print(json.dumps({"made": made, "already": [r.name for r in chosen if states[r.name] == "made"], "failed": failed}))
    return 1 if failed else 0
