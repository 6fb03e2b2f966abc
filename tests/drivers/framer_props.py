"""Helpers for the framer property tests of every codec: a strict framer that fails on codec
exceptions (the shared Framer counts and swallows them), chunking, comparable counters."""

from __future__ import annotations

from drivers.framing import REASONS, Framer, Skip


def strict_framer(extract) -> tuple[Framer, list]:
    errors: list = []

    def checked(buf, start):
        try:
            res = extract(buf, start)
            if isinstance(res, Skip):
                assert res.count >= 1 and res.reason in REASONS, res
            elif res is not None:
                assert 0 < res.size <= len(buf) - start, res
            return res
        except Exception as exc:  # noqa: BLE001 - reported by the test
            errors.append(exc)
            raise

    return Framer(checked), errors


def feed_all(extract, chunks) -> tuple[list, Framer]:
    f, errors = strict_framer(extract)
    out = []
    for c in chunks:
        out += f.feed(c)
    assert not errors, errors
    return out, f


def split(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({min(c, len(data)) for c in cuts})
    out, prev = [], 0
    for p in points:
        out.append(data[prev:p])
        prev = p
    return out + [data[prev:]]


def comparable(f: Framer) -> tuple:
    s = f.stats
    # garbage counts resynchronisation events, which depend on chunking; the bytes do not
    return (s.frames, s.bytes_dropped, s.bad_checksum, s.bad_length, s.bad_payload, len(f))
