"""One typed msgpack codec per topic, hardened against whatever the network delivers.

msgspec can raise more than DecodeError/ValidationError on hostile bytes (invalid UTF-8, deep nesting), and it
has no size limit, so the size cap is checked first and every failure is turned into a counted, logged drop.
"""

from __future__ import annotations

import logging
from typing import Generic, TypeVar, cast

import msgspec

from schemas.messages import Struct
from schemas.topics import Topic

T = TypeVar("T", bound=Struct)
log = logging.getLogger(__name__)

_DECODE_FAILURES = (
    msgspec.DecodeError,
    msgspec.ValidationError,
    UnicodeDecodeError,
    RecursionError,
    ValueError,
    TypeError,
    OverflowError,
)

_encoder = msgspec.msgpack.Encoder()


def encode(message: Struct) -> bytes:
    return _encoder.encode(message)


class Codec(Generic[T]):
    """Decode one topic's payloads; counts what it refuses instead of raising."""

    def __init__(self, topic: Topic) -> None:
        self.topic = topic
        self._decoder = msgspec.msgpack.Decoder(topic.type)
        self.oversized = 0
        self.invalid = 0

    def decode(self, payload: bytes, key: str = "") -> T | None:
        if len(payload) > self.topic.max_bytes:
            self.oversized += 1
            log.warning(
                "dropped %d-byte payload on %s: over the %d-byte cap",
                len(payload),
                key or self.topic.name,
                self.topic.max_bytes,
            )
            return None
        try:
            # The decoder was built for topic.type, which is T for a Codec[T].
            return cast(T, self._decoder.decode(payload))
        except _DECODE_FAILURES as exc:
            self.invalid += 1
            log.warning("dropped undecodable payload on %s: %s", key or self.topic.name, exc)
            return None
