"""MCAP recording of JSON messages with JSON-Schema channels (Foxglove reads both).

Crash safety: chunks are small (64 KiB, zstd) and a chunk is also closed (and the file flushed)
once it holds more than ``flush_interval`` (0.8 s) of log time, so a SIGKILL loses at most that
plus the gap between two writes: under 1 s (``shared/reference/stack.md`` section 5.3). Timestamps are the caller's clock (virtual time in
lockstep), so a lockstep recording is byte-identical across runs with the same seed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from common.jsonenc import encoder as _enc


class McapRecorder:
    def __init__(self, path: str | Path, *, chunk_size: int = 64 * 1024, flush_interval: float = 0.8,
                 profile: str = "", library: str = "auv-onboard"):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        self._w = Writer(self._f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._w.start(profile=profile, library=library)
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._seq: dict[int, int] = {}
        self.flush_interval = flush_interval
        self._chunk_start_ns: int | None = None
        self.messages = 0
        self.closed = False

    def channel(self, topic: str, schema_name: str, schema: dict[str, Any]) -> int:
        if topic in self._channels:
            return self._channels[topic]
        sid = self._schemas.get(schema_name)
        if sid is None:
            sid = self._w.register_schema(name=schema_name, encoding="jsonschema",
                                          data=json.dumps(schema, sort_keys=True).encode())
            self._schemas[schema_name] = sid
        cid = self._w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self._channels[topic] = cid
        self._seq[cid] = 0
        return cid

    def write(self, channel_id: int, t: float, payload: Any) -> None:
        """Record ``payload`` (JSON-able, or bytes already encoded) at time ``t`` seconds."""
        data = payload if isinstance(payload, (bytes, bytearray)) else _enc.encode(payload)
        ns = int(round(t * 1e9))
        seq = self._seq[channel_id]
        self._seq[channel_id] = seq + 1
        self._w.add_message(channel_id=channel_id, log_time=ns, data=bytes(data), publish_time=ns, sequence=seq)
        self.messages += 1
        if self._chunk_start_ns is None:
            self._chunk_start_ns = ns
        elif ns - self._chunk_start_ns >= self.flush_interval * 1e9:
            self._w.flush()
            self._chunk_start_ns = None

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self._w.finish()
        finally:
            self._f.close()

    def __enter__(self) -> "McapRecorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_messages(path: str | Path, topics: list[str] | None = None):
    """Yield (topic, log_time_s, decoded JSON) from a recording (complete or truncated)."""
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader
    from mcap.records import Channel, Message

    channels: dict[int, str] = {}
    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False).records:
                if isinstance(rec, Channel):
                    channels[rec.id] = rec.topic
                elif isinstance(rec, Message):
                    topic = channels.get(rec.channel_id, "")
                    if topics is None or topic in topics:
                        yield topic, rec.log_time / 1e9, json.loads(rec.data)
        except (McapError, EOFError, ValueError):
            return  # truncated tail: what was readable has been yielded
