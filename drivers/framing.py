"""Incremental, resynchronising framer shared by every device codec.

A device codec supplies one function, ``extract(buf, start)``, in the style of rock's
``iodrivers_base::extractPacket``: given the buffer and the offset of its first unconsumed byte
(search with ``buf.find(x, start)``, read with ``struct.unpack_from(fmt, buf, start + k)``; never
copy the whole buffer) it answers with exactly one of

* ``Packet(size, frame)`` - the ``size`` bytes from ``start`` are one valid frame, decoded to
  ``frame``;
* ``Skip(count, reason)`` - drop ``count`` bytes from ``start`` (garbage, a bad checksum, a bad
  length...); ``reason`` is one of ``REASONS``;
* ``None`` - the bytes so far are a valid prefix; wait for more.

``Framer.feed(chunk)`` calls it until it waits, keeps the remainder, caps the buffer at
``max_buffer`` bytes (dropping from the front, counted as ``overflow``) and counts every byte it
dropped, by reason. It never raises on input bytes: a codec's ``extract`` that raised would be a
bug, and the framer counts it as ``bad_payload`` and resynchronises one byte on, so a daemon
never dies of a malformed frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field, asdict
from typing import Any, Callable, Generic, NamedTuple, TypeVar

F = TypeVar("F")


class DecodeError(ValueError):
    """A byte string that is not a valid message of the protocol."""


class Packet(NamedTuple, Generic[F]):
    size: int
    frame: F


class Skip(NamedTuple):
    count: int
    reason: str  # one of REASONS


REASONS = ("garbage", "bad_checksum", "bad_length", "bad_payload", "overflow")


@dataclass
class FramerStats:
    """Counters a driver publishes as part of its health."""

    bytes_in: int = 0
    frames: int = 0
    bytes_dropped: int = 0
    garbage: int = 0  # resynchronisation events (bytes are in bytes_dropped)
    bad_checksum: int = 0
    bad_length: int = 0
    bad_payload: int = 0
    overflow: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


Extractor = Callable[[bytearray, int], "Packet[Any] | Skip | None"]


@dataclass
class Framer(Generic[F]):
    extract: Extractor
    max_buffer: int = 65536
    stats: FramerStats = field(default_factory=FramerStats)

    def __post_init__(self) -> None:
        self._buf = bytearray()

    def __len__(self) -> int:
        return len(self._buf)

    def reset(self) -> None:
        """Forget buffered bytes (after a reconnect); the counters stay."""
        self._buf.clear()

    def feed(self, chunk: bytes) -> list[F]:
        st = self.stats
        st.bytes_in += len(chunk)
        buf = self._buf
        buf += chunk
        out: list[F] = []
        pos = 0
        n = len(buf)
        extract = self.extract
        while pos < n:
            try:
                res = extract(buf, pos)
            except Exception:  # a codec bug must not kill the caller: count and step on
                res = Skip(1, "bad_payload")
            if res is None:
                break
            if isinstance(res, Skip):
                k = max(1, min(res.count, n - pos))
                st.bytes_dropped += k
                setattr(st, res.reason, getattr(st, res.reason) + 1)
                pos += k
                continue
            size = res.size
            if size <= 0 or size > n - pos:
                st.bytes_dropped += 1
                st.bad_payload += 1
                pos += 1
                continue
            st.frames += 1
            out.append(res.frame)
            pos += size
        if pos:
            del buf[:pos]
        if len(buf) > self.max_buffer:
            # A frame that announces more than the cap can never complete: drop the oldest
            # bytes and let the next feed resynchronise on a later header.
            excess = len(buf) - self.max_buffer
            del buf[:excess]
            st.bytes_dropped += excess
            st.overflow += 1
        return out

