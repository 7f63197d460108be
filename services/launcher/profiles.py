"""Deployment profiles, read from deploy/profiles.toml, and the process plan they turn into."""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
SERVICES_DIR = ROOT / "services"
PROFILES_FILE = ROOT / "deploy" / "profiles.toml"
SOURCES = ("camera", "sim")
DEFAULT_SOURCE = "sim"  # a new user sees the whole system run with nothing attached


class ProfileError(ValueError):
    """The profiles file is malformed, or a profile or service it names is unknown."""


@dataclass(frozen=True)
class ServiceEntry:
    name: str
    args: tuple[str, ...] = ()
    source: str | None = None  # a frame source runs only when `--source` names it


@dataclass(frozen=True)
class Profiles:
    services: dict[str, ServiceEntry]
    profiles: dict[str, tuple[str, ...]]
    path: Path = field(default=PROFILES_FILE)

    def members(self, profile: str, source: str = DEFAULT_SOURCE) -> list[ServiceEntry]:
        """The profile's services in file order, with the frame sources other than `source` left out."""
        if profile not in self.profiles:
            raise ProfileError(f"unknown profile {profile!r} (profiles in {self.path}: {', '.join(self.profiles)})")
        entries = [self.services[n] for n in self.profiles[profile]]
        return [e for e in entries if e.source is None or e.source == source]


def _entry(name: str, raw: Any, path: Path) -> ServiceEntry:
    if not isinstance(raw, dict):
        raise ProfileError(f"{path}: [services.{name}] must be a table")
    unknown = set(raw) - {"args", "source"}
    if unknown:
        raise ProfileError(f"{path}: [services.{name}] has unknown keys {sorted(unknown)}")
    args = raw.get("args", [])
    if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
        raise ProfileError(f"{path}: services.{name}.args must be a list of strings")
    source = raw.get("source")
    if source is not None and source not in SOURCES:
        raise ProfileError(f"{path}: services.{name}.source must be one of {SOURCES}")
    return ServiceEntry(name=name, args=tuple(args), source=source)


def load_profiles(path: Path = PROFILES_FILE) -> Profiles:
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ProfileError(f"cannot read profiles file {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"profiles file {path} is malformed: {exc}") from None
    services = {name: _entry(name, raw, path) for name, raw in data.get("services", {}).items()}
    profiles: dict[str, tuple[str, ...]] = {}
    for pname, names in data.get("profiles", {}).items():
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise ProfileError(f"{path}: profiles.{pname} must be a list of service names")
        missing = [n for n in names if n not in services]
        if missing:
            raise ProfileError(f"{path}: profile {pname!r} names services with no [services.*] entry: {missing}")
        profiles[pname] = tuple(names)
    if not profiles:
        raise ProfileError(f"{path} defines no [profiles]")
    return Profiles(services=services, profiles=profiles, path=path)


def service_exists(name: str) -> bool:
    return (SERVICES_DIR / name / "main.py").is_file()
