"""Renders deploy/docker-compose.yml from the profiles, so the two cannot drift apart.

Docker networks carry no multicast, so every service connects to the `router` service by name. Compose profiles
are OR-ed (a service runs when any of its profiles is active), so each launcher run `up --profile P --source S`
gets one compose profile: `P` for the default source (sim) and `P-S` for the others; `docker compose --profile all-camera up`
is `uavugv up --profile all --source camera`.
"""

from __future__ import annotations

import json

from services.launcher.profiles import DEFAULT_SOURCE, SOURCES, Profiles

ROUTER_PORT = 7447
GATEWAY_PORT = 8080
ROUTER_ENDPOINT = f"tcp/router:{ROUTER_PORT}"

HEADER = """\
# Generated from deploy/profiles.toml by `uavugv up --compose > deploy/docker-compose.yml`; do not edit by hand
# (tests/test_launcher_compose.py fails when the two disagree).
#
#   docker compose -f deploy/docker-compose.yml --profile all up        # = uavugv up --profile all
#   docker compose -f deploy/docker-compose.yml --profile all-camera up # = uavugv up --profile all --source camera
#
# The camera reads UAVUGV_CAMERA_SOURCE (a path under /app/data, mounted from ./data, or a device index).
# The gateway is published on the host's loopback only, like `uavugv up`.
"""


def compose_profiles(profiles: Profiles, name: str) -> list[str]:
    """The compose profiles a service belongs to: one per (launcher profile, source) run that starts it."""
    entry = profiles.services[name]
    out: list[str] = []
    for pname, members in profiles.profiles.items():
        if name not in members:
            continue
        for source in SOURCES:
            if entry.source is not None and entry.source != source:
                continue
            out.append(pname if source == DEFAULT_SOURCE else f"{pname}-{source}")
    return out


def service_command(profiles: Profiles, name: str) -> list[str]:
    cmd = ["run", name, *profiles.services[name].args, "--connect", ROUTER_ENDPOINT]
    if name == "gateway":
        cmd += ["--host", "0.0.0.0", "--port", str(GATEWAY_PORT)]
    return cmd


def _flow(items: list[str]) -> str:
    return "[" + ", ".join(json.dumps(i) for i in items) + "]"


def render(profiles: Profiles) -> str:
    lines = [
        HEADER.rstrip("\n"),
        "",
        "x-uavugv: &uavugv",
        "  image: uavugv:latest",
        "  build: {context: .., dockerfile: deploy/Dockerfile}",
        "  restart: on-failure",
        "  environment:",
        "    UAVUGV_VEHICLE: ${UAVUGV_VEHICLE:-uav1}",
        "    UAVUGV_CAMERA_SOURCE: ${UAVUGV_CAMERA_SOURCE:-}",
        "  volumes:",
        "    - ../data:/app/data:ro",
        "",
        "services:",
        "  router:",
        "    <<: *uavugv",
        f"    command: {_flow(['router', '--listen', f'tcp/0.0.0.0:{ROUTER_PORT}'])}",
        f'    ports: ["127.0.0.1:{ROUTER_PORT}:{ROUTER_PORT}"]',
    ]
    used = [n for n in profiles.services if compose_profiles(profiles, n)]
    for name in used:
        lines += [
            "",
            f"  {name}:",
            "    <<: *uavugv",
            f"    command: {_flow(service_command(profiles, name))}",
            f"    profiles: {_flow(compose_profiles(profiles, name))}",
            "    depends_on: [router]",
        ]
        if name == "gateway":
            lines.append(f'    ports: ["127.0.0.1:{GATEWAY_PORT}:{GATEWAY_PORT}"]')
    return "\n".join(lines) + "\n"
