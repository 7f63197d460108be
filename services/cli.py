"""The `uavugv` command. Each subcommand lives in its own module and is imported only when run, so that
`uavugv topic list` does not pay for torch, and one area's missing extra never breaks another's command.
"""

from __future__ import annotations

import importlib
import logging
import os
import sys

# Longest matching prefix wins; the target is "module:function" taking the remaining argv.
COMMANDS: dict[str, tuple[str, str]] = {
    "up": ("services.launcher.main:main", "start a profile: router + services as processes"),
    "demo": ("services.launcher.demo:main", "the main job: the whole system, live status, summary"),
    "run": ("services.cli:run_service", "run one service in the foreground: uavugv run NAME [flags]"),
    "router": ("services.router.main:main", "a Zenoh router"),
    "topic": ("services.tools.topic:main", "list / echo / hz topics"),
    "bench transport": ("services.tools.bench_transport:main", "frame latency and throughput over Zenoh"),
    "dataset generate": ("services.sim.dataset:main", "render a YOLO-layout dataset from the simulated lab"),
    "dataset make": ("services.sim.recipes:main", "generate the named sets of recipes.toml that are missing"),
    "dataset show": ("services.sim.show:main", "contact-sheet PNG of random frames with boxes and labels"),
    "dataset ingest": ("services.sim.ingest:main", "real lab: frames + VICON CSV + YOLO labels to our layout"),
    "dataset filter": ("services.sim.filters:main", "drop blurry, static and duplicate frames; report counts"),
    "dataset meetings": ("services.sim.meetings:main", "count the frames that show two UGVs inside each other"),
    "bench sim": ("services.sim.bench:main", "simulated-lab frames per second at 320/640 per renderer"),
    "train detector": ("services.detector.train:main", "train the YOLOv5 UGV detector on a YOLO-layout dataset"),
    "eval detector": ("services.detector.evaluate:main", "detector mAP/precision/recall/latency on a dataset split"),
    "eval detector-sets": ("services.detector.sets:main", "the detector on many sets against #4's targets"),
    "bench detector": ("services.detector.bench:main", "detector ms/frame p50/p99, PyTorch and ONNX Runtime"),
    "export detector": ("services.detector.export:main", "a detector training checkpoint -> shipped .pt + .onnx"),
    "train collision": ("services.collision.train:main", "train DroNet on a collision dataset"),
    "train heading": ("services.heading.train:main", "train the heading ANN (paper preset by default) on frames.csv"),
    "eval heading": ("services.heading.eval:main", "heading Table II (JSON) + geometric baseline + paper figures"),
    "eval heading-sets": ("services.heading.sets:main", "one heading model on many sets against #5's targets, pooled"),
    "study heading-seeds": ("services.heading.study:main", "the paper's seed study: MaxAE/MAE/RMSE over N seeds"),
    "train heading-crop": ("services.heading.crop:main", "train the heading crop CNN (box crop + features) on images"),
    "train heading-refiner": ("services.heading.refiner:main", "train the box refiner run before the heading crop CNN"),
    "train heading-pairs": ("services.heading.pairs_train:main", "train the splitter of boxes round two UGVs"),
    "build heading-ensemble": (
        "services.heading.ensemble:main",
        "average crop models as one (heading_crop.pt + .onnx)",
    ),
    "build heading-pairs-ensemble": (
        "services.heading.pairs_ensemble:main",
        "average pair splitters as one (heading_pairs.pt + .onnx)",
    ),
    "eval collision": ("services.collision.evaluate:eval_main", "collision accuracy/precision/recall/f1/auc"),
    "bench collision": ("services.collision.evaluate:bench_main", "collision inference ms per frame on CPU"),
    "bench heading": ("services.heading.bench:main", "heading service ms per frame, model by model, on CPU"),
    "train landing": ("services.landing.train:main", "train the learned landing-pad model"),
    "eval landing": ("services.landing.evaluate:eval_main", "landing precision/recall/offset error"),
    "eval closed-loop": ("services.evaluate.closedloop:main", "randomised closed-loop trials in the sim (JSON)"),
    "bench latency": ("services.evaluate.latency:main", "frame-to-command latency and FPS through Zenoh processes"),
}

SERVICES = ("camera", "detector", "heading", "collision", "landing", "controller", "gateway", "sim", "router")


def run_service(argv: list[str]) -> int:
    if not argv or argv[0] not in SERVICES:
        print(f"usage: uavugv run NAME [flags]   (NAME: {', '.join(SERVICES)})", file=sys.stderr)
        return 2
    mod = importlib.import_module(f"services.{argv[0]}.main")
    code = int(mod.main(argv[1:]) or 0)
    # The service has closed its Zenoh session; what is left is interpreter teardown of torch / ONNX Runtime /
    # pybullet, which can take seconds on a loaded machine. Skip it so SIGTERM ends a service well within 2 s.
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


def _usage() -> str:
    lines = ["usage: uavugv COMMAND [args]", "", "commands:"]
    lines += [f"  {name:<22} {desc}" for name, (_, desc) in sorted(COMMANDS.items())]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0 if argv else 2
    for n in (3, 2, 1):
        name = " ".join(argv[:n])
        if len(argv) >= n and name in COMMANDS:
            target = COMMANDS[name][0]
            mod_name, func = target.split(":")
            fn = getattr(importlib.import_module(mod_name), func)
            try:
                return int(fn(argv[n:]) or 0)
            except FileNotFoundError as exc:  # a missing dataset or weights file: the message says what to do
                if os.environ.get("UAVUGV_TRACEBACK"):
                    raise
                print(f"uavugv {name}: {exc}", file=sys.stderr)
                return 2
    print(f"uavugv: unknown command {' '.join(argv[:2])!r}\n\n{_usage()}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
