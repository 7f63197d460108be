"""A failed trial of a batch is replayed alone in the batch's world with the batch's flags."""

from __future__ import annotations

from services.evaluate.closedloop import replay_command


def test_replay_keeps_the_flags_and_the_world() -> None:
    argv = ["--trials", "200", "--seed", "560000", "--workers", "2", "--json", "--out", "runs/x"]
    argv += ["--set", "avoid_vy_mps=0.4", "--fps=10", "--world-seed=7"]
    cmd = replay_command(argv, 560037, 7)
    assert cmd == "uavugv eval closed-loop --trials 1 --seed 560037 --world-seed 7 --set avoid_vy_mps=0.4 --fps=10"
    assert replay_command([], 3, 3) == "uavugv eval closed-loop --trials 1 --seed 3 --world-seed 3"
    assert "'a b'" in replay_command(["--inputs", "a b"], 1, 1)  # quoted for a shell
