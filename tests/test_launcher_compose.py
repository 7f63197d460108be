"""deploy/docker-compose.yml mirrors deploy/profiles.toml: it is what the generator renders from the profiles,
and the rendering itself keeps the profiles' meaning (who runs where, with which arguments, through the router)."""

from __future__ import annotations

import re

from conftest import ROOT

from services.launcher.compose import ROUTER_ENDPOINT, compose_profiles, render, service_command
from services.launcher.profiles import DEFAULT_SOURCE, SOURCES, load_profiles, service_exists

COMPOSE = ROOT / "deploy" / "docker-compose.yml"


def _services(text: str) -> dict[str, list[str]]:
    """Compose service name -> its lines, from the two-space-indented blocks under `services:`."""
    body = text.split("\nservices:\n", 1)[1]
    out: dict[str, list[str]] = {}
    current = None
    for line in body.splitlines():
        if m := re.match(r"^  ([a-z_]+):$", line):
            current = m.group(1)
            out[current] = []
        elif current and line.startswith("    "):
            out[current].append(line.strip())
    return out


def test_compose_file_is_rendered_from_profiles() -> None:
    expected = render(load_profiles())
    assert COMPOSE.read_text() == expected, "regenerate: uavugv up --compose > deploy/docker-compose.yml"


def test_compose_services_match_profiles() -> None:
    profiles = load_profiles()
    services = _services(COMPOSE.read_text())
    in_profiles = {n for members in profiles.profiles.values() for n in members}
    assert set(services) == in_profiles | {"router"}
    assert 'command: ["router", "--listen", "tcp/0.0.0.0:7447"]' in services["router"]
    for name in in_profiles:
        block = "\n".join(services[name])
        cmd = service_command(profiles, name)
        assert cmd[:2] == ["run", name] and ROUTER_ENDPOINT in cmd  # no multicast in Docker: connect explicitly
        assert all(f'"{a}"' in block for a in profiles.services[name].args)
        for pname, members in profiles.profiles.items():
            for source in SOURCES:
                run = pname if source == DEFAULT_SOURCE else f"{pname}-{source}"
                starts = name in members and profiles.services[name].source in (None, source)
                assert (run in compose_profiles(profiles, name)) == starts, (name, run)
                assert (f'"{run}"' in block) == starts, (name, run)


def test_profiles_split_is_the_whole_system() -> None:
    profiles = load_profiles()
    drone, ground, every = (set(profiles.profiles[p]) for p in ("drone", "ground", "all"))
    assert drone | ground == every and not drone & ground
    assert "gateway" in ground and "camera" in drone
    # The services that exist today are in the profiles (the rest are skipped until they land).
    assert all(service_exists(n) for n in ("camera", "gateway"))
