"""Shared transport code for every service: Zenoh flags, typed pub/sub, settings, freshness, the loop."""

from services.runtime.codec import Codec, encode
from services.runtime.freshness import Freshness
from services.runtime.node import Inbox, Node, Publisher
from services.runtime.settings import NodeSettings, SettingsError, build_settings, load_settings
from services.runtime.transport import DEFAULT_ROUTER, ZenohOptions, add_zenoh_args, open_session, options_from_args

__all__ = [
    "DEFAULT_ROUTER",
    "Codec",
    "Freshness",
    "Inbox",
    "Node",
    "NodeSettings",
    "Publisher",
    "SettingsError",
    "ZenohOptions",
    "add_zenoh_args",
    "build_settings",
    "encode",
    "load_settings",
    "open_session",
    "options_from_args",
]
