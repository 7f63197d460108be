"""`uavugv bench transport --json` runs end to end (router it starts, and peer-to-peer) and prints its keys."""

from __future__ import annotations

import json
import subprocess

from conftest import uavugv


def test_bench_transport_json() -> None:
    proc = uavugv(
        "bench", "transport", "--json", "--pings", "20", "--warmup", "5", "--duration", "0.3", "--size", "320",
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    result = json.loads(out)
    for path in ("router", "peer"):
        for k in ("one_way_p50_ms", "one_way_p99_ms", "rtt_p50_ms", "rtt_p99_ms", "frames_per_s", "mb_per_s"):
            assert result[f"{path}_{k}"] > 0, (path, k)
        assert result[f"{path}_samples"] + result[f"{path}_lost"] == 20
        assert result[f"{path}_one_way_p50_ms"] <= result[f"{path}_one_way_p99_ms"]
        assert f"{path}: one-way p50" in err  # the summary line on stderr
    assert result["payload_bytes"] > 320 * 320
