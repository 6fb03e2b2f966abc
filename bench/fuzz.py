"""Framer fuzzing: every codec's framer is fed generated inputs (random chunks, mutated valid
frames, truncations, valid frames interleaved with garbage, and valid frames after garbage that
holds no sync byte) and must never raise and never lose a valid frame. Seeded.

    python bench/fuzz.py [--inputs N] [--seed S] [--codec NAME] [--json]

One input is one generated case: a byte string (a CAN frame sequence for DroneCAN) fed in random
pieces. Per codec it prints the inputs, the exceptions (from ``feed`` itself, and those raised
inside the codec's extractor that ``Framer`` catches and counts as ``bad_payload``: a codec bug
either way; both must be 0), and, for the "valid frames after sync-free garbage" generator, the
valid frames fed and the frames lost (must be 0: every one must come out, equal to its decode
alone). Exit status 1 if any count that must be 0 is not.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._table import emit  # noqa: E402
from drivers.ahrs import xbus  # noqa: E402
from drivers.depth import keller  # noqa: E402
from drivers.dvl import commands, pd0, pd6  # noqa: E402
from drivers.micron import codec as seanet  # noqa: E402
from drivers.thrusters import dronecan_codec as dc  # noqa: E402


# --------------------------------------------------------------------------- valid frames


def _byte_frames() -> dict[str, tuple]:
    """codec -> (make_framer, [valid frames], sync bytes, kind). kind "prefix": the protocol has
    no start marker and garbage before a frame becomes part of it (DVL command replies)."""
    from bench.drivers import _stream_frames

    s = _stream_frames()
    head = s["SeaNet mtHeadData (200 bins)"][1]
    micron = [head, seanet.HeadData(device_type=0x11, head_status=0x10, sweep_code=0, hd_ctrl=0x2307,
                                    range_scale=100, txn=0, gain=84, slope=125, ad_span=77, ad_low=40,
                                    heading_offset=0, ad_interval=52, left_lim=2400, right_lim=4000,
                                    step_size=16, bearing=10, bins=bytes(50), adc8on=True).encode()]
    pd6_lines = [ln + b"\n" for ln in s["RDI PD6 line"][1].split(b"\n") if ln]
    mt = s["Xsens MTData2"][1]
    xb = [mt, xbus.XbusMessage(0x30, b"").encode() if hasattr(xbus, "XbusMessage") else mt]
    kel_rep = [keller.ChannelReply(1, 1.5, 0).encode(), keller.ChannelReply(250, -0.25, 0).encode(),
               keller.InitReply(1, 5, 20, 24, 10, 0, 0).encode()]
    kel_req = [keller.InitRequest(1).encode(), keller.ReadChannelRequest(1, keller.Channel.P1).encode(),
               keller.ReadChannelRequest(250, keller.Channel.TOB1).encode()]
    cmd = [commands.CommandReply("CR1").encode(), commands.CommandReply("").encode(),
           commands.CommandReply("Explorer DVL\r\nVersion 51.40").encode()]
    return {
        "micron SeaNet": (seanet.make_framer, micron, b"@", "frame"),
        "dvl PD6": (pd6.make_framer, pd6_lines, b":", "frame"),
        "dvl PD0": (pd0.make_framer, [s["RDI PD0 ensemble"][1]], b"\x7f", "frame"),
        "ahrs Xbus": (xbus.make_framer, xb, bytes([xbus.PREAMBLE]), "frame"),
        "depth Keller reply": (keller.make_reply_framer, kel_rep, bytes(range(1, 251)), "frame"),
        "depth Keller request": (keller.make_request_framer, kel_req, bytes(range(1, 251)), "frame"),
        "dvl command reply": (commands.make_reply_framer, cmd, commands.PROMPT, "prefix"),
    }


class _Counting:
    """Wraps a codec's extractor: counts the exceptions ``Framer`` would otherwise swallow."""

    __slots__ = ("fn", "raised", "last")

    def __init__(self, fn):
        self.fn, self.raised, self.last = fn, 0, None

    def __call__(self, buf, start):
        try:
            return self.fn(buf, start)
        except Exception as e:  # noqa: BLE001
            self.raised += 1
            self.last = f"{type(e).__name__}: {e}"
            raise


def _pieces(rng: random.Random, data: bytes):
    """``data`` split at 0-3 random points."""
    n = len(data)
    if n < 2:
        return (data,)
    cuts = sorted(rng.randrange(1, n) for _ in range(rng.randrange(4)))
    out, prev = [], 0
    for c in cuts:
        out.append(data[prev:c])
        prev = c
    out.append(data[prev:])
    return out


def fuzz_bytes(name: str, make, frames: list[bytes], sync: bytes, kind: str, n: int, seed: int) -> dict:
    rng = random.Random(f"{seed}:{name}")
    rb = rng.randbytes
    fr = make()
    ext = _Counting(fr.extract)
    fr.extract = ext
    feed = fr.feed
    # every valid frame's decode when fed alone (the reference for "not lost")
    ref = []
    for f in frames:
        g = make()
        out = g.feed(f)
        assert len(out) == 1, (name, f, out)
        ref.append(out[0])
    nosync = bytes(b for b in range(256) if b not in sync)
    if kind == "prefix":
        nosync = bytes(b for b in nosync if b not in b"\r\n ")  # whitespace would be stripped anyway
    table = bytes(nosync[x % len(nosync)] for x in range(256))  # any byte -> a sync-free byte
    feed_raised = 0
    last_err = None
    valid_fed = lost = 0
    t0 = time.perf_counter()
    gens = 5
    for i in range(n):
        g = i % gens
        try:
            if g == 0:    # random chunk, streamed (buffer state carries over)
                feed(rb(rng.randrange(1, 48)))
            elif g == 1:  # a valid frame with 1-3 bytes mutated (or an inserted / deleted byte)
                fr.reset()
                b = bytearray(frames[rng.randrange(len(frames))])
                for _ in range(rng.randrange(1, 4)):
                    op = rng.randrange(4)
                    k = rng.randrange(len(b))
                    if op == 0:
                        b[k] ^= 1 << rng.randrange(8)
                    elif op == 1:
                        b[k] = rng.randrange(256)
                    elif op == 2:
                        b.insert(k, rng.randrange(256))
                    elif len(b) > 1:
                        del b[k]
                for p in _pieces(rng, bytes(b)):
                    feed(p)
            elif g == 2:  # a truncated frame, sometimes followed by another truncation
                fr.reset()
                f = frames[rng.randrange(len(frames))]
                feed(f[:rng.randrange(len(f))])
                if rng.random() < 0.5:
                    f = frames[rng.randrange(len(frames))]
                    feed(f[rng.randrange(len(f)):])
            elif g == 3:  # valid frames interleaved with random garbage (sync bytes allowed)
                fr.reset()
                parts = []
                for _ in range(rng.randrange(1, 4)):
                    parts.append(rb(rng.randrange(0, 24)))
                    parts.append(frames[rng.randrange(len(frames))])
                for p in _pieces(rng, b"".join(parts)):
                    feed(p)
            else:         # valid frames after garbage with no sync byte: every frame must come out
                fr.reset()
                parts, want = [], []
                for _ in range(rng.randrange(1, 4)):
                    junk = rb(rng.randrange(0, 24)).translate(table)
                    k = rng.randrange(len(frames))
                    parts.append(junk)
                    parts.append(frames[k])
                    want.append(k)
                got = []
                for p in _pieces(rng, b"".join(parts)):
                    got += feed(p)
                valid_fed += len(want)
                if kind == "prefix":
                    ok = [j for j, k in enumerate(want) if j < len(got) and got[j].text.endswith(ref[k].text)]
                    lost += len(want) - len(ok) + max(0, len(got) - len(want))
                else:
                    lost += sum(1 for j, k in enumerate(want) if j >= len(got) or got[j] != ref[k])
                    lost += max(0, len(got) - len(want))  # a frame made of garbage counts too
        except Exception as e:  # noqa: BLE001
            feed_raised += 1
            last_err = f"{type(e).__name__}: {e}"
            fr = make()
            ext = _Counting(fr.extract) if not isinstance(fr.extract, _Counting) else fr.extract
            fr.extract = ext
            feed = fr.feed
    dt = time.perf_counter() - t0
    st = fr.stats
    return {"codec": name, "inputs": n, "exceptions": feed_raised + ext.raised, "valid_fed": valid_fed,
            "frames_lost": lost, "frames_out": st.frames, "inputs_per_s": n / dt if dt else 0.0,
            "error": last_err or ext.last or ""}


# --------------------------------------------------------------------------- DroneCAN


def _can_transfers() -> list[list[dc.CanFrame]]:
    out = []
    for k in range(5):
        out.append(dc.encode(dc.EscStatus(error_count=k, voltage=24.0, current=3.0, temperature=300.0,
                                          rpm=1000 * k - 2000, power_rating_pct=50, esc_index=k), 20 + k, k))
        out.append(dc.encode(dc.RawCommand.from_setpoints((0.5, -0.5, 1.0, -1.0, 0.1 * k)), 10, k))
        out.append(dc.encode(dc.NodeStatus(uptime_sec=k, health=0, mode=0, sub_mode=0,
                                           vendor_specific_status_code=k), 20 + k, k))
    return out


def fuzz_can(n: int, seed: int) -> dict:
    name = "thrusters DroneCAN"
    rng = random.Random(f"{seed}:{name}")
    rb = rng.randbytes
    transfers = _can_transfers()
    ra = dc.TransferReassembler()
    ext = _Counting(ra._feed)
    ra._feed = ext
    ref = []
    for tr in transfers:
        r = dc.TransferReassembler()
        got = [x for x in (r.feed(f, 0.0) for f in tr) if x is not None]
        assert len(got) == 1
        ref.append(got[0])
    ts = 0.0
    feed_raised = 0
    last_err = None
    valid_fed = lost = 0

    def make_frame(no_sot: bool = False) -> dc.CanFrame:
        data = bytearray(rb(rng.randrange(0, 9)))
        if no_sot and data:
            data[-1] &= 0x7F  # tail byte without start-of-transfer: can begin nothing
        elif no_sot:
            data = bytearray(b"\x00")
        return dc.CanFrame(rng.getrandbits(29), bytes(data), rng.random() < 0.95)

    # cheap generators: pools of random frames, drawn from at random (fresh ones are mixed in)
    pool = [make_frame() for _ in range(8192)]
    pool_nosot = [make_frame(True) for _ in range(8192)]

    def rand_frame(no_sot: bool = False) -> dc.CanFrame:
        if rng.random() < 0.05:
            return make_frame(no_sot)
        return (pool_nosot if no_sot else pool)[rng.getrandbits(13)]

    t0 = time.perf_counter()
    for i in range(n):
        g = i % 5
        ts += 0.001
        try:
            if g == 0:    # random frames, streamed
                ra.feed(rand_frame(), ts)
                ra.feed(rand_frame(), ts)
            elif g == 1:  # a valid transfer with a mutated frame (id or data)
                tr = list(transfers[rng.randrange(len(transfers))])
                k = rng.randrange(len(tr))
                f = tr[k]
                d = bytearray(f.data)
                if d and rng.random() < 0.7:
                    d[rng.randrange(len(d))] ^= 1 << rng.randrange(8)
                    tr[k] = dc.CanFrame(f.can_id, bytes(d), f.is_extended)
                else:
                    tr[k] = dc.CanFrame(f.can_id ^ (1 << rng.randrange(29)), f.data, f.is_extended)
                for f in tr:
                    ra.feed(f, ts)
            elif g == 2:  # truncations: frames of a transfer missing, or a frame's data cut
                tr = transfers[rng.randrange(len(transfers))]
                keep = [f for f in tr if rng.random() < 0.6]
                if keep and rng.random() < 0.5:
                    f = keep[-1]
                    keep[-1] = dc.CanFrame(f.can_id, f.data[:rng.randrange(len(f.data) + 1)], f.is_extended)
                for f in keep:
                    ra.feed(f, ts)
            elif g == 3:  # valid transfers interleaved with random frames
                ra.reset()
                for _ in range(rng.randrange(1, 3)):
                    for _ in range(rng.randrange(3)):
                        ra.feed(rand_frame(), ts)
                    for f in transfers[rng.randrange(len(transfers))]:
                        ra.feed(f, ts)
            else:         # valid transfers after garbage frames that cannot start a transfer
                ra.reset()
                want, got = [], []
                for _ in range(rng.randrange(1, 4)):
                    for _ in range(rng.randrange(4)):
                        x = ra.feed(rand_frame(no_sot=True), ts)
                        if x is not None:
                            got.append(x)
                    k = rng.randrange(len(transfers))
                    want.append(k)
                    for f in transfers[k]:
                        x = ra.feed(f, ts)
                        if x is not None:
                            got.append(x)
                valid_fed += len(want)
                lost += sum(1 for j, k in enumerate(want) if j >= len(got) or
                            (got[j].source_node_id, got[j].message) != (ref[k].source_node_id, ref[k].message))
                lost += max(0, len(got) - len(want))
        except Exception as e:  # noqa: BLE001
            feed_raised += 1
            last_err = f"{type(e).__name__}: {e}"
    dt = time.perf_counter() - t0
    return {"codec": name, "inputs": n, "exceptions": feed_raised + ext.raised, "valid_fed": valid_fed,
            "frames_lost": lost, "frames_out": ra.stats.transfers if hasattr(ra.stats, "transfers") else 0,
            "inputs_per_s": n / dt if dt else 0.0, "error": last_err or ext.last or ""}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--inputs", type=int, default=1_000_000, help="generated inputs per codec")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--codec", action="append", help="only this codec (substring; repeatable)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    if args.inputs < 1:
        ap.error("--inputs must be >= 1")
    rows = []
    want = [c.lower() for c in args.codec or []]
    for name, (make, frames, sync, kind) in _byte_frames().items():
        if want and not any(w in name.lower() for w in want):
            continue
        rows.append(fuzz_bytes(name, make, frames, sync, kind, args.inputs, args.seed))
        if not args.json:
            print(f"{name}: done", file=sys.stderr, flush=True)
    if not want or any(w in "thrusters dronecan" for w in want):
        rows.append(fuzz_can(args.inputs, args.seed))
    emit(f"framer fuzzing, {args.inputs:,} inputs per codec, seed {args.seed}", rows, args.json,
         notes=["exceptions and frames_lost must be 0; valid_fed = frames fed after sync-free garbage"])
    bad = [r["codec"] for r in rows if r["exceptions"] or r["frames_lost"]]
    if bad:
        print(f"FAILED: {', '.join(bad)}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
