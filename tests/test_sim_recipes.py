"""`uavugv dataset make`: the committed recipes parse, selection by name and tag, and a set made, kept, remade
after an interruption and refused when its folder holds another set."""

from __future__ import annotations

import json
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
    assert all_sets["heading_ho"].args == ["--frames", "800", "--seed", "23", "--imgsz", "640"]
    assert len(select(all_sets, ["@collision-heldout"])) == 6 and len(select(all_sets, ["@landing-train"])) == 4
    # Two recipes of one task may share a seed only as twins: the same frames labelled two ways (`--amodal`), both
    # on the same side of the train/test line. Any other shared seed would put the same frames in two sets.
    by_seed: dict[tuple[str, str], list[recipes.Recipe]] = {}
    for r in all_sets.values():
        by_seed.setdefault((_opt(r.args, "--task", "detection"), _opt(r.args, "--seed", "0")), []).append(r)
    for key, group in by_seed.items():
        frames = {tuple(a for a in r.args if a != "--amodal") for r in group}
        roles = {any("test" in t or "heldout" in t or "tune" in t for t in r.tags) for r in group}
        assert len(frames) == 1 and len(roles) == 1, f"recipes {[r.name for r in group]} share {key}: sets overlap"
    assert any(len(g) == 2 for g in by_seed.values())  # the amodal twins are there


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
    (root / "tiny" / "meta.json").write_text(json.dumps({**meta, "seed": 99}))
    assert state(tiny, root) == "differs"
    assert recipes.main(argv) == 2
    assert "hold other sets" in capsys.readouterr().err

    # Drawn by another renderer than the cards' sets: made by its recipe, but the figures will not be the cards'.
    (root / "tiny" / "meta.json").write_text(json.dumps({**meta, "renderer": "tiny"}))
    assert recipes.main(argv) == 0 and "tiny drawn without egl" in capsys.readouterr().err
    assert recipes.main(["--list", *argv]) == 0 and " tiny " in capsys.readouterr().out
