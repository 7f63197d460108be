"""`uavugv dataset make`: the committed recipes parse, selection by name and tag, and a set made, kept, remade
after an interruption and refused when its folder holds another set."""

from __future__ import annotations

import json
import shutil
import threading
import time
from pathlib import Path

import pytest

from services.sim import recipes
from services.sim.recipes import load, select, state

TINY = '[tiny]\nargs = "--frames 3 --seed 5 --imgsz 64"\ntags = ["t"]\n\n[tiny2]\nargs = "--frames 2 --seed 6 --imgsz 64"\ntags = ["t"]\n'  # fmt: skip


def test_committed_recipes_parse_and_hold_the_cards_sets() -> None:
    all_sets = load()
    heldout = select(all_sets, ["@heading-heldout"])
    assert len(heldout) == 14 and len(select(all_sets, ["@heading-tune"])) == 12
    assert len(select(all_sets, ["@heading-train"])) == 10
    # The first held-out set as the heading card gives it (seed 23, 800 frames, the paper's lab at 640).
    # It names --ugv-path-clear 0: drawn before UGVs kept clear of each other by default, as every older recipe.
    assert all_sets["heading_ho"].args == ["--frames", "800", "--seed", "23", "--imgsz", "640", "--ugv-path-clear", "0"]
    assert all("--ugv-path-clear" in r.args for r in all_sets.values())
    assert len(select(all_sets, ["@collision-heldout"])) == 6 and len(select(all_sets, ["@landing-train"])) == 4
    # Two recipes of one task may share a seed only as twins: the same frames labelled two ways (`--amodal`), or
    # drawn again where UGVs met (`--ugv-path-clear`), both on the same side of the train/test line. Any other
    # shared seed would put the same frames in two sets.
    by_seed: dict[tuple[str, str], list[recipes.Recipe]] = {}
    for r in all_sets.values():
        by_seed.setdefault((_opt(r.args, "--task", "detection"), _opt(r.args, "--seed", "0")), []).append(r)
    for key, group in by_seed.items():
        frames = {tuple(a for a in _without(r.args, "--ugv-path-clear") if a != "--amodal") for r in group}
        roles = {any("test" in t or "heldout" in t or "tune" in t for t in r.tags) for r in group}
        assert len(frames) == 1 and len(roles) == 1, f"recipes {[r.name for r in group]} share {key}: sets overlap"
    assert any(len(g) == 2 for g in by_seed.values())  # the amodal twins are there


def _without(args: list[str], flag: str) -> list[str]:
    return args[: args.index(flag)] + args[args.index(flag) + 2 :] if flag in args else args


def _opt(args: list[str], flag: str, default: str) -> str:
    return args[args.index(flag) + 1] if flag in args else default


def test_select_keeps_order_once_each_and_names_what_is_wrong(tmp_path: Path) -> None:
    (tmp_path / "r.toml").write_text(TINY)
    rs = load(tmp_path / "r.toml")
    assert [r.name for r in select(rs, ["tiny2", "@t"])] == ["tiny2", "tiny"]
    with pytest.raises(ValueError, match="tags: t"):
        select(rs, ["@nope"])
    with pytest.raises(ValueError, match="no recipe named 'nope'"):
        select(rs, ["nope"])


@pytest.mark.parametrize(
    "body, message",
    [('[a]\nargs = "--frames 3 --out x"\n', "may not set --out"), ('[a]\nargs = "--frames x"\n', "do not parse"),
     ("[a]\ntags = []\n", "needs args")],
)  # fmt: skip
def test_bad_recipes_are_refused(tmp_path: Path, body: str, message: str) -> None:
    (tmp_path / "r.toml").write_text(body)
    with pytest.raises(ValueError, match=message):
        load(tmp_path / "r.toml")


def test_make_generates_keeps_remakes_and_refuses(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rfile, root = tmp_path / "r.toml", tmp_path / "data"
    rfile.write_text(TINY)
    argv = ["tiny", "--root", str(root), "--recipes", str(rfile), "--quiet"]
    assert recipes.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == {"made": ["tiny"], "already": [], "failed": []}
    tiny = load(rfile)["tiny"]
    assert state(tiny, root) == "made" and (root / "tiny" / "frames.csv").exists()
    assert not (root / "tiny.log").exists()  # a log is kept only for a set that failed
    first = (root / "tiny" / "frames.csv").read_bytes()

    assert recipes.main(argv) == 0  # nothing to do the second time
    assert json.loads(capsys.readouterr().out)["already"] == ["tiny"]

    (root / "tiny" / "meta.json").unlink()  # as an interrupted run leaves it
    assert state(tiny, root) == "partial"
    assert recipes.main(argv) == 0 and (root / "tiny" / "frames.csv").read_bytes() == first

    meta = json.loads((root / "tiny" / "meta.json").read_text())
    assert meta["config"]["ugv_path_clear_s"] == 4.0  # the generate default
    # A set drawn before a scene option existed is the set the option's old default (WorldConfig's) draws: the set
    # of a recipe that names that value, not of one left at generate's new default.
    old = {k: v for k, v in meta["config"].items() if k != "ugv_path_clear_s"}
    (root / "tiny" / "meta.json").write_text(json.dumps({**meta, "config": old}))
    assert state(tiny, root) == "differs"
    pinned = recipes.Recipe("tiny", [*tiny.args, "--ugv-path-clear", "0"])
    assert state(pinned, root) == "made"
    (root / "tiny" / "meta.json").write_text(json.dumps({**meta, "config": {**old, "ugv_path_clear_s": 2.0}}))
    assert state(tiny, root) == "differs" and state(pinned, root) == "differs"
    (root / "tiny" / "meta.json").write_text(json.dumps({**meta, "seed": 99}))
    assert state(tiny, root) == "differs"
    assert recipes.main(argv) == 2
    assert "hold other sets" in capsys.readouterr().err

    # Drawn by another renderer than the cards' sets: made by its recipe, but the figures will not be the cards'.
    (root / "tiny" / "meta.json").write_text(json.dumps({**meta, "renderer": "tiny"}))
    assert recipes.main(argv) == 0 and "tiny drawn without egl" in capsys.readouterr().err
    assert recipes.main(["--list", *argv]) == 0 and " tiny " in capsys.readouterr().out


def test_two_makes_share_the_sets(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A set locked by another `dataset make` is left to it and taken up when the lock goes: not made again when the
    other finished it, made here when the other stopped without finishing it."""
    rfile, root = tmp_path / "r.toml", tmp_path / "data"
    rfile.write_text(TINY)
    root.mkdir()
    sets = load(rfile)
    for other_finishes in (True, False):
        for name in ("tiny", "tiny2"):
            shutil.rmtree(root / name, ignore_errors=True)
        lock = recipes.take_lock(root, "tiny2")  # another make, busy with tiny2
        assert lock is not None and recipes.take_lock(root, "tiny2") is None
        failed: list[list[str]] = []
        worker = threading.Thread(
            target=lambda out=failed: out.append(recipes.make([sets["tiny"], sets["tiny2"]], root, 2, False))
        )
        worker.start()
        deadline = time.monotonic() + 120  # a failed tiny must fail the test, not hang it
        while state(sets["tiny"], root) != "made" and worker.is_alive() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert worker.is_alive() and state(sets["tiny2"], root) == "missing"  # tiny2 left to the lock's holder
        if other_finishes:
            assert (
                recipes.main(["tiny2", "--root", str(tmp_path / "elsewhere"), "--recipes", str(rfile), "--quiet"]) == 0
            )
            shutil.copytree(tmp_path / "elsewhere" / "tiny2", root / "tiny2")
            made_at = (root / "tiny2" / "frames.csv").stat().st_mtime_ns
        lock.close()
        worker.join(timeout=120)
        assert failed == [[]] and state(sets["tiny2"], root) == "made"
        err = capsys.readouterr().err
        if other_finishes:
            assert "tiny2: made meanwhile" in err and (root / "tiny2" / "frames.csv").stat().st_mtime_ns == made_at
        else:
            assert "start tiny2" in err


def test_the_cores_are_shared_among_the_jobs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Each set's generate process gets cores // jobs workers: all of them for one set at a time."""
    rfile, root = tmp_path / "r.toml", tmp_path / "data"
    rfile.write_text(TINY)
    seen: list[list[str]] = []
    real = recipes.subprocess.Popen

    def popen(cmd: list[str], **kw: object) -> object:
        seen.append(cmd)
        return real(cmd, **kw)  # type: ignore[call-overload]

    monkeypatch.setattr(recipes.subprocess, "Popen", popen)
    monkeypatch.setattr(recipes.os, "cpu_count", lambda: 4)
    for jobs, want in (("1", "4"), ("8", "1")):
        seen.clear()
        shutil.rmtree(root, ignore_errors=True)
        assert recipes.main(["@t", "--root", str(root), "--recipes", str(rfile), "--quiet", "--jobs", jobs]) == 0
        assert f"{want} worker(s) each" in capsys.readouterr().err
        assert len(seen) == 2 and all(c[c.index("--workers") + 1] == want for c in seen)
        assert state(load(rfile)["tiny2"], root) == "made"
