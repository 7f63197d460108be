"""Typed service settings, taken from CLI > environment > file > defaults.

A service declares its settings as a msgspec Struct that extends `NodeSettings`; the loader derives the
command-line flags from the fields, so a setting has one name everywhere: field `rate_hz` is `--rate-hz`,
`UAVUGV_RATE_HZ` (or `UAVUGV_<SERVICE>_RATE_HZ`, which wins) and `rate_hz` in a TOML/JSON file.
Validation is msgspec's, against the bounds in the type; a refused value names its setting.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import tomllib
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import msgspec
from msgspec import Meta

from services.runtime.transport import DEFAULT_ROUTER, ZenohOptions

log = logging.getLogger(__name__)
S = TypeVar("S", bound="NodeSettings")

Vehicle = Annotated[str, Meta(pattern=r"^[a-z0-9_\-]{1,32}$")]


class SettingsError(ValueError):
    """A setting was given a value it cannot take."""


class NodeSettings(msgspec.Struct, kw_only=True, forbid_unknown_fields=True):
    vehicle: Vehicle = "uav1"
    mode: Literal["client", "peer", "router"] = "client"
    connect: list[str] = msgspec.field(default_factory=lambda: [DEFAULT_ROUTER])
    listen: list[str] = msgspec.field(default_factory=list)
    zenoh_config: str | None = None
    multicast: bool = False
    status_period_s: Annotated[float, Meta(gt=0.0, le=60.0)] = 1.0
    log_level: Literal["debug", "info", "warning", "error"] = "info"
    # Raise the process's niceness to at least this at start (Linux/macOS). Services off the frame-to-command path
    # (collision, landing) can yield the two cores to the detector when they contend.
    nice: Annotated[int, Meta(ge=0, le=19)] = 0

    def zenoh(self) -> ZenohOptions:
        return ZenohOptions(
            mode=self.mode,
            connect=tuple(self.connect),
            listen=tuple(self.listen),
            config_file=self.zenoh_config,
            multicast=self.multicast,
        )


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def _base_type(tp: Any) -> Any:
    """Strip Annotated and `| None` to find what argparse has to parse."""
    if typing.get_origin(tp) is Annotated:
        tp = typing.get_args(tp)[0]
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and len(args) == 1:
        return _base_type(args[0])
    return tp


def add_settings_args(parser: argparse.ArgumentParser, cls: type[NodeSettings]) -> None:
    parser.add_argument(
        "--config", default=None, metavar="FILE", help="settings file (TOML or JSON); env UAVUGV_CONFIG"
    )
    hints = typing.get_type_hints(cls, include_extras=True)
    for f in msgspec.structs.fields(cls):
        tp = _base_type(hints[f.name])
        default = f.default if f.default is not msgspec.NODEFAULT else "(list)"
        help_text = f"default: {default!r}"
        if tp is bool:
            parser.add_argument(
                _flag(f.name), dest=f.name, default=None, action=argparse.BooleanOptionalAction, help=help_text
            )
        elif typing.get_origin(tp) is list:
            parser.add_argument(
                _flag(f.name), dest=f.name, default=None, action="append", help=help_text + " (repeatable)"
            )
        elif typing.get_origin(tp) is Literal:
            parser.add_argument(
                _flag(f.name), dest=f.name, default=None, choices=[str(a) for a in typing.get_args(tp)], help=help_text
            )
        else:
            parser.add_argument(_flag(f.name), dest=f.name, default=None, help=help_text)


def _read_file(path: str) -> dict[str, Any]:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise SettingsError(f"cannot read settings file {path}: {exc}") from None
    try:
        data = json.loads(text) if p.suffix == ".json" else tomllib.loads(text)
    except (ValueError, tomllib.TOMLDecodeError) as exc:
        raise SettingsError(f"settings file {path} is malformed: {exc}") from None
    if not isinstance(data, dict):
        raise SettingsError(f"settings file {path} must hold a table of settings")
    return data


def _from_env(cls: type[NodeSettings], service: str, environ: typing.Mapping[str, str]) -> dict[str, Any]:
    hints = typing.get_type_hints(cls, include_extras=True)
    out: dict[str, Any] = {}
    for f in msgspec.structs.fields(cls):
        for var in (f"UAVUGV_{f.name.upper()}", f"UAVUGV_{service.upper()}_{f.name.upper()}"):
            if var in environ:
                value: Any = environ[var]
                if typing.get_origin(_base_type(hints[f.name])) is list:
                    value = [v for v in value.split(",") if v]
                out[f.name] = value
    return out


def _explain(exc: msgspec.ValidationError) -> str:
    text = str(exc)
    m = re.search(r"at `\$\.(\w+)", text)
    if m:
        return f"setting {m.group(1)!r}: {text.split(' - at ')[0]}"
    m = re.search(r"unknown field `(\w+)`", text)
    if m:
        return f"unknown setting {m.group(1)!r}"
    return text


def _file_settings(cls: type[NodeSettings], service: str, data: dict[str, Any]) -> dict[str, Any]:
    """One file can serve every service: top-level settings are shared, a `[service]` table overrides them for
    that service, and the tables of other services are left to them."""
    fields = {f.name for f in msgspec.structs.fields(cls)}
    out = {k: v for k, v in data.items() if k in fields or not isinstance(v, dict)}
    section = data.get(service)
    if service not in fields and isinstance(section, dict):
        out.update(section)
    return out


def build_settings(
    cls: type[S],
    service: str,
    cli: dict[str, Any],
    config_file: str | None = None,
    environ: typing.Mapping[str, str] | None = None,
) -> S:
    environ = os.environ if environ is None else environ
    merged: dict[str, Any] = {}
    path = config_file or environ.get("UAVUGV_CONFIG")
    if path:
        merged.update(_file_settings(cls, service, _read_file(path)))
    merged.update(_from_env(cls, service, environ))
    merged.update({k: v for k, v in cli.items() if v is not None})
    try:
        return msgspec.convert(merged, cls, strict=False)
    except msgspec.ValidationError as exc:
        raise SettingsError(_explain(exc)) from None


def load_settings(cls: type[S], service: str, argv: list[str] | None = None, description: str | None = None) -> S:
    """Parse argv into settings; exits with status 2 and a message naming the setting on a bad value."""
    parser = argparse.ArgumentParser(prog=f"uavugv run {service}", description=description)
    add_settings_args(parser, cls)
    args = vars(parser.parse_args(argv))
    config_file = args.pop("config")
    try:
        settings = build_settings(cls, service, args, config_file)
    except SettingsError as exc:
        parser.error(str(exc))
    logging.basicConfig(level=settings.log_level.upper(), format="%(asctime)s %(name)s %(levelname)s %(message)s")
    log.info("%s settings: %s", service, msgspec.json.encode(settings).decode())
    return settings
