"""Onboard daemon timing in real time: control-loop period jitter, DVL -> navigator -> RawCommand
latency and the daemon's CPU share, in two deployments:

* **emulated**: the daemon and the world (simulator + five emulators) in one process, serial
  devices on ptys, the ESC bank on the python-can virtual bus;
* **hil**: the daemon alone, in hardware mode, against ``auv hil`` in another process (ptys
  behind its links, the ESC bank on its socketcand server); the bridge's sensor output timing
  error (a measurement frame's last byte written - its deadline) comes from its ``sim/timing``.

Either way zenoh publishes on a free loopback port and the daemon records MCAP to a temporary file.

    python bench/runtime.py [--json] [--seconds S] [--warmup W] [--mode all|emulated|hil] [--quick]
    python bench/runtime.py --lockstep [--json] [--quick] [--repeat N]

``--lockstep`` measures instead the speed of the whole stack in virtual time: ``auv scenario
wall-follow --lockstep``, ``auv scenario step --lockstep`` and ``auv run --emulated --lockstep``,
each in fresh processes as a user runs it, after a warm-up process (the gain and numba caches
filled), the best of ``--repeat`` reported (a shared machine disturbs some). Per case: the
start-up (process start -> first control tick, CPU and wall), and the simulated seconds per CPU
second after the first tick (x real time per core; goal >= 20 for the two scenarios, start-up
<= 1.5 s CPU).

One daemon run per case (emulated: control rate 10, 20, 50, 100 Hz and 100 Hz with the
RawCommand rate raised to 100 Hz; hil: 20 Hz, 100 Hz, 100 Hz with 100 Hz RawCommand; ``--quick``:
one 100 Hz case per mode); each run measures everything over the same window of ``--seconds``
s, after ``--warmup`` s for the drivers to configure and start streaming. Every row carries the
1-minute load average at the end of its window (the machine is shared).

Goals: 100 Hz with p99 jitter < 1 ms; DVL -> RawCommand latency p99 < 5 ms at 100 Hz; CPU < 30 %
of one core at 20 Hz emulated (world included), < 15 % in HIL (the daemon alone); the bridge's
sensor output timing error p99 < 2 ms. ``--json`` prints one strict JSON object (a figure with
no samples is null, never NaN).
"""

from __future__ import annotations

import argparse
import bisect
import dataclasses
import json
import os
import platform
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench._table import emit  # noqa: E402
from common.clock import Clock, run  # noqa: E402
from common.realtime import RealtimeConfig  # noqa: E402
from messages.sensors import DvlSample  # noqa: E402
from drivers.thrusters.dronecan_codec import RawCommand, parse_can_id  # noqa: E402
from drivers.transport.can import CanTransport  # noqa: E402
from onboard.runtime.config import DaemonConfig, load_config  # noqa: E402
from onboard.runtime.daemon import Daemon  # noqa: E402
from scenarios.emulated import EmulatedVehicle  # noqa: E402
from world.emulators.dvl import DvlEmulator  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIG = ROOT / "config" / "girona500.toml"
GOAL_JITTER_P99_US = 1000.0
GOAL_LATENCY_P99_MS = 5.0
GOAL_CPU_PCT = {"emulated": 30.0, "hil": 15.0}
GOAL_BRIDGE_LATE_P99_MS = 2.0
TIMED = ("ahrs", "dvl", "micron")      # the bridge's streaming sensors (the depth sensor is polled)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def case_config(cfg: DaemonConfig, rate: float, port: int, command_rate: float | None,
                realtime: RealtimeConfig = RealtimeConfig()) -> DaemonConfig:
    rt = cfg.runtime
    devices = rt.devices
    if command_rate is not None:
        thr = devices.thrusters
        devices = dataclasses.replace(devices, thrusters=dataclasses.replace(
            thr, driver={**thr.driver, "command_rate": command_rate}))
    rt = dataclasses.replace(rt, runtime=dataclasses.replace(rt.runtime, control_rate=rate, realtime=realtime),
                             zenoh=dataclasses.replace(rt.zenoh, listen=(f"tcp/127.0.0.1:{port}",)),
                             devices=devices)
    return dataclasses.replace(cfg, runtime=rt)


def pct(a, q) -> float:
    return float(np.percentile(a, q)) if len(a) else float("nan")


class Probe:
    """Time stamps taken by hooks and wrappers; nothing in the daemon is changed."""

    def __init__(self, warmup: float, seconds: float):
        self.warmup, self.seconds = warmup, seconds
        self.win0 = self.win1 = None           # perf_counter window, set at the first tick
        self.tick_end: list[float] = []        # on_tick hook (end of control_tick)
        self.tick_wall: list[float] = []       # control_tick wall duration, in window
        self.tick_late: list[float] = []       # control_tick entry - its deadline, in window
        self.ticks: list[tuple[float, float]] = []  # (start, end) of every tick from the window on
        self.tick_cpu = 0.0                    # main-thread CPU inside control_tick, in window
        self.plant_cpu = 0.0                   # main-thread CPU in Simulator.advance_to (plant loop)
        self.dvl_writes: list[float] = []      # DVL ensemble's last byte in the pty
        self.dvl_ingest: list[float] = []      # DvlSample through the navigator (measurement hook)
        self.raw: list[float] = []             # RawCommand transfer's last frame sent
        self.cpu0 = self.cpu1 = None           # (perf, process_time, thread_time)
        self.overruns0 = self.overruns1 = 0
        self.in_tick = False
        self.streaming: list[str] = []         # drivers streaming at the end of the window
        self.load_1m = float("nan")            # load average at the end of the window
        self.bridge_late: dict[str, list[float]] = {}  # HIL: the bridge's lateness, ms, in window

    def in_window(self, t: float) -> bool:
        return self.win0 is not None and self.win0 <= t <= self.win1

    def snap(self):
        return time.perf_counter(), time.process_time(), time.thread_time()


def instrument(d: Daemon, pr: Probe, world) -> None:
    """Wrap the daemon's control tick and hook its ticks and measurements (and, emulated, time
    the world's plant loop)."""
    orig_tick = d.control.tick

    def timed_tick(t):
        s = time.perf_counter()
        th = time.thread_time()
        pr.in_tick = True
        try:
            orig_tick(t)
        finally:
            pr.in_tick = False
        e = time.perf_counter()
        if pr.in_window(s):
            pr.tick_wall.append(e - s)
            pr.tick_late.append(s - t)  # t is the ticker's deadline, on the same perf_counter base
            pr.tick_cpu += time.thread_time() - th
        if pr.win0 is not None and s >= pr.win0 - 1.0:
            pr.ticks.append((s, e))  # also after the window: latency look-ups need them

    d.control.tick = timed_tick

    def time_plant() -> None:
        sim = world.sim
        orig_adv = sim.advance_to

        def adv(t):
            if pr.in_tick:
                return orig_adv(t)
            th = time.thread_time()
            r = orig_adv(t)
            if pr.in_window(time.perf_counter()):
                pr.plant_cpu += time.thread_time() - th
            return r
        sim.advance_to = adv

    def on_tick(daemon, _t):
        now = time.perf_counter()
        if pr.win0 is None:
            pr.win0 = now + pr.warmup
            pr.win1 = pr.win0 + pr.seconds
            if world is not None:
                time_plant()
        if pr.cpu0 is None and now >= pr.win0:
            pr.cpu0 = pr.snap()
            pr.overruns0 = daemon.overruns
        if pr.in_window(now):
            pr.tick_end.append(now)
        elif pr.cpu1 is None and pr.win1 is not None and now > pr.win1:
            pr.cpu1 = pr.snap()
            pr.load_1m = os.getloadavg()[0]
            pr.overruns1 = daemon.overruns
            pr.streaming = sorted(n for n, drv in daemon.drivers.items() if drv.health().state == "streaming")
        if pr.win1 is not None and now > pr.win1 + 0.3:
            daemon.stop()  # the window and its look-ahead are over

    d.on_tick.append(on_tick)

    def on_meas(name, m):
        if name == "dvl" and isinstance(m, DvlSample):
            pr.dvl_ingest.append(time.perf_counter())

    d.measurement_hooks.append(on_meas)


class Stamps:
    """Class-level stamps for the run (restored on exit): the RawCommand transfers the daemon
    sends and, emulated, the DVL ensembles the in-process emulator writes."""

    def __init__(self, pr: Probe, raw_node: int, dvl: bool):
        self.pr, self.raw_node, self.dvl = pr, raw_node, dvl

    def __enter__(self) -> "Stamps":
        pr, raw_node = self.pr, self.raw_node
        self.own_send = "send" in DvlEmulator.__dict__
        self.orig_dvl_send = orig_dvl_send = DvlEmulator.send
        self.orig_can_send = orig_can_send = CanTransport.send
        self.orig_can_send_nowait = orig_can_send_nowait = CanTransport.send_nowait

        async def dvl_send(emu, data, data_frame=False):
            await orig_dvl_send(emu, data, data_frame)
            if emu.pinging:  # while pinging the unit only sends ensembles
                pr.dvl_writes.append(time.perf_counter())  # the ensemble's last byte is in the pty

        def stamp(can_id, data):
            if data and data[-1] & 0x40:  # end of transfer
                cid = parse_can_id(can_id)
                if not cid.service and cid.data_type_id == RawCommand.DTID and cid.source_node_id == raw_node:
                    pr.raw.append(time.perf_counter())

        async def can_send(tr, can_id, data, extended=True):
            await orig_can_send(tr, can_id, data, extended)
            stamp(can_id, data)

        def can_send_nowait(tr, frames):  # the control tick's own send: one transfer
            sent = orig_can_send_nowait(tr, frames)
            if sent:
                stamp(*frames[-1][:2])
            return sent

        if self.dvl:
            DvlEmulator.send = dvl_send
        CanTransport.send = can_send
        CanTransport.send_nowait = can_send_nowait
        return self

    def __exit__(self, *exc) -> None:
        if self.dvl:
            if self.own_send:
                DvlEmulator.send = self.orig_dvl_send
            else:
                del DvlEmulator.send
        CanTransport.send = self.orig_can_send
        CanTransport.send_nowait = self.orig_can_send_nowait


async def one_case(clock: Clock, cfg: DaemonConfig, rate: float, warmup: float, seconds: float,
                   command_rate: float | None, bridge: "BridgeProcess | None" = None,
                   realtime: RealtimeConfig = RealtimeConfig()) -> dict:
    """One daemon run: emulated (``bridge`` None), or in hardware mode against ``bridge``."""
    port = free_port()
    c = case_config(cfg, rate, port, command_rate, realtime)
    pr = Probe(warmup, seconds)
    raw_node = c.runtime.devices.thrusters.driver.get("node_id", 10)
    with tempfile.TemporaryDirectory(prefix="bench-runtime-") as tmp:
        rec = Path(tmp) / "run.mcap"
        if bridge is None:
            v = EmulatedVehicle(c, clock, record=rec, zenoh=True)
            d = await v.start()
            instrument(d, pr, v.world)
            runner = v.run
        else:
            d = Daemon(c, clock, record=rec, zenoh=True)
            instrument(d, pr, None)
            runner = d.run
        with Stamps(pr, raw_node, dvl=bridge is None):
            # on_tick stops the daemon once the window is over; the duration is only a bound
            # (start-up, e.g. first-call compilation, can hold the loop for seconds)
            summary = await runner(duration=warmup + seconds + 60.0)
        rec_bytes = rec.stat().st_size if rec.exists() else 0
    if bridge is not None:
        await clock.sleep(1.2)  # the bridge's last sim/timing of the window
        bridge.collect(pr)
    published = sum(d.bus.published.values()) if d.bus is not None else 0
    return {"rate": rate, "command_rate": command_rate or c.runtime.devices.thrusters.driver.get("command_rate", 20.0),
            "probe": pr, "rec_bytes": rec_bytes, "published": published, "streaming": pr.streaming,
            "summary": summary, "mode": "emulated" if bridge is None else "hil",
            "sched": sched_label(summary.get("realtime"), bridge.scheduling() if bridge is not None else None)}


def sched_label(daemon: dict | None, bridge: dict | None) -> str:
    """What the daemon's (and in hil the bridge's: "daemon / bridge") event loop thread ran
    under: "fifo 50", "other", "other (fifo 50 refused)"; "+ qos 0us" when the daemon held a
    CPU latency request (system-wide: the bridge's CPUs too)."""
    def one(s: dict | None) -> str:
        if s is None:
            return "?"
        if s["policy"] == "fifo":
            return f"fifo {s['priority']}"
        return f"other (fifo {s['requested']} refused)" if s.get("refused") else "other"
    lat = (daemon or {}).get("cpu_latency")
    qos = "" if not lat else (f" + qos {lat['requested_us']}us" if lat["granted"] else " + qos refused")
    return (one(daemon) if bridge is None else f"{one(daemon)} / {one(bridge)}") + qos


class BridgeProcess:
    """``auv hil`` in another process for one case, and its ``sim/timing`` over zenoh."""

    def __init__(self, tmp: Path, rt_priority: int = 0):
        self.tmp, self.rt_priority = tmp, rt_priority
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.config = tmp / "daemon.toml"
        args = [sys.executable, "-m", "cli", "hil", "--no-record", "--link-dir", str(tmp / "links"),
                "--listen", self.endpoint, "--daemon-listen", f"tcp/127.0.0.1:{free_port()}",
                "--serve", f"thrusters=socketcand:127.0.0.1:{free_port()}", "--write-config", str(self.config),
                "--rt-priority", str(rt_priority)]
        self.err = open(tmp / "bridge.err", "w")
        self.p = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=self.err, text=True,
                                  env={**os.environ, "PYTHONPATH": str(ROOT)})
        line = self.p.stdout.readline()
        if not line:
            self.err.close()
            raise RuntimeError(f"auv hil did not start: {(tmp / 'bridge.err').read_text()[-2000:]}")
        self.info = json.loads(line)
        self.timing: list[dict] = []
        self.lock = threading.Lock()
        import zenoh
        from shore.client import zenoh_config
        self.sess = zenoh.open(zenoh.Config.from_json5(json.dumps(zenoh_config(self.endpoint))))
        self.sub = self.sess.declare_subscriber(f"auv/{self.info['vehicle']}/sim/timing", self._on)

    def _on(self, sample) -> None:
        msg = json.loads(sample.payload.to_bytes())
        with self.lock:
            self.timing.append(msg)

    def collect(self, pr: Probe) -> None:
        """The DVL ensembles' write stamps (when each write began: the daemon, in another
        process, may read an ensemble before the bridge stamps its end), and each streaming
        sensor's lateness in the window."""
        with self.lock:
            msgs = list(self.timing)
        writes = []
        pr.bridge_late = {n: [] for n in TIMED}
        for m in msgs:
            for name, dev in m["devices"].items():
                if name == "dvl":
                    writes.extend(dev["started"])
                if name in pr.bridge_late:
                    pr.bridge_late[name].extend(late for t, late in zip(dev["written"], dev["late_ms"])
                                                if late is not None and pr.in_window(t))
        pr.dvl_writes = sorted(writes)

    def scheduling(self) -> dict:
        """The bridge's event loop thread (its main thread: tid = pid) as the kernel has it."""
        policy = os.sched_getscheduler(self.p.pid) & ~getattr(os, "SCHED_RESET_ON_FORK", 0)
        fifo = policy == os.SCHED_FIFO
        return {"requested": self.rt_priority, "policy": "fifo" if fifo else "other",
                "priority": os.sched_getparam(self.p.pid).sched_priority if fifo else 0,
                "refused": None if fifo or not self.rt_priority else "see the bridge's log"}

    def close(self) -> None:
        self.sess.close()
        self.p.terminate()
        try:
            self.p.wait(20)
        except subprocess.TimeoutExpired:
            self.p.kill()
            self.p.wait(10)
        self.err.close()


def run_hil_case(rate: float, command_rate: float | None, warmup: float, seconds: float,
                 realtime: RealtimeConfig = RealtimeConfig(), bridge_rt_priority: int = 0) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-hil-") as tmp:
        bridge = BridgeProcess(Path(tmp), bridge_rt_priority)
        try:
            cfg = load_config(bridge.config)
            return run(lambda clock: one_case(clock, cfg, rate, warmup, seconds, command_rate, bridge,
                                              realtime),
                       lockstep=False)
        finally:
            bridge.close()


def latency(pr: Probe) -> dict[str, list[float]]:
    """Per DVL sample ingested in the window (s from the ensemble's last byte): to the ingest
    (a), to the next tick's start, to the RawCommand after that tick (b), to the next RawCommand."""
    starts = [s for s, _e in pr.ticks]
    raw, writes = pr.raw, pr.dvl_writes
    out = {"a": [], "to_tick": [], "b": [], "next": []}
    used = set()
    for h in pr.dvl_ingest:
        i = bisect.bisect_right(writes, h) - 1   # the last ensemble written before the ingest
        if not pr.in_window(h) or i < 0 or i in used:
            continue
        used.add(i)
        w = writes[i]
        out["a"].append(h - w)
        j = bisect.bisect_right(raw, h)
        if j < len(raw):
            out["next"].append(raw[j] - w)
        k = bisect.bisect_right(starts, h)  # first control tick that starts after the ingest
        if k < len(starts):
            out["to_tick"].append(starts[k] - w)
            # its setpoints are in the first RawCommand sent after that tick began (the tick
            # writes it; when the transport cannot take it at once, the tx task does, after it)
            r = bisect.bisect_right(raw, starts[k])
            if r < len(raw):
                out["b"].append(raw[r] - w)
    return out


def analyse(res: dict, seconds: float) -> dict:
    pr: Probe = res["probe"]
    period = 1.0 / res["rate"]
    te = np.array(pr.tick_end)
    jit = np.abs(np.diff(te) - period) * 1e6 if te.size > 1 else np.array([])
    tw = np.array(pr.tick_wall) * 1e6
    ts = np.array([s for s, _e in pr.ticks if pr.in_window(s)])
    start_jit = np.abs(np.diff(ts) - period) * 1e6 if ts.size > 1 else np.array([])
    rw = np.array([t for t in pr.raw if pr.in_window(t)])
    raw_jit = np.abs(np.diff(rw) - period) * 1e6 if rw.size > 1 else np.array([])
    out = {"mode": res["mode"], "rate": res["rate"], "command_rate": res["command_rate"], "sched": res["sched"],
           "ticks": int(te.size),
           "load_1m": pr.load_1m,
           "start_jitter_p99_us": pct(start_jit, 99), "raw_jitter_p50_us": pct(raw_jit, 50),
           "raw_jitter_p99_us": pct(raw_jit, 99),
           "jitter_p50_us": pct(jit, 50), "jitter_p99_us": pct(jit, 99),
           "jitter_max_us": float(jit.max()) if jit.size else float("nan"),
           "overruns": pr.overruns1 - pr.overruns0,
           "late_p50_us": pct(np.array(pr.tick_late) * 1e6, 50), "late_p99_us": pct(np.array(pr.tick_late) * 1e6, 99),
           "tick_p50_us": pct(tw, 50), "tick_p99_us": pct(tw, 99),
           "tick_max_us": float(tw.max()) if tw.size else float("nan")}
    lat = {k: np.array(v) * 1e3 for k, v in latency(pr).items()}
    out.update(dvl_samples=len(lat["a"]),
               ingest_p50_ms=pct(lat["a"], 50), ingest_p99_ms=pct(lat["a"], 99),
               next_raw_p50_ms=pct(lat["next"], 50), next_raw_p99_ms=pct(lat["next"], 99),
               tick_p50_ms=pct(lat["to_tick"], 50), tick_p99_ms=pct(lat["to_tick"], 99),
               causal_p50_ms=pct(lat["b"], 50), causal_p99_ms=pct(lat["b"], 99))
    nan = float("nan")
    wall = pr.cpu1[0] - pr.cpu0[0] if pr.cpu0 and pr.cpu1 else nan
    cpu = (lambda i: 100 * (pr.cpu1[i] - pr.cpu0[i]) / wall) if pr.cpu0 and pr.cpu1 else (lambda i: nan)
    out.update(wall_s=wall, cpu_process_pct=cpu(1), cpu_main_thread_pct=cpu(2),
               cpu_control_tick_pct=100 * pr.tick_cpu / wall, cpu_plant_sim_pct=100 * pr.plant_cpu / wall)
    if res["mode"] == "hil":
        every = [x for n in TIMED for x in pr.bridge_late.get(n, [])]
        out.update(bridge_frames=len(every), bridge_late_p50_ms=pct(every, 50), bridge_late_p99_ms=pct(every, 99),
                   bridge_late_max_ms=max(every) if every else nan,
                   **{f"{n}_late_p99_ms": pct(pr.bridge_late.get(n, []), 99) for n in TIMED})
    out.update(raw_per_s=sum(1 for t in pr.raw if pr.in_window(t)) / seconds,
               zenoh_msgs=res["published"], mcap_bytes=res["rec_bytes"], streaming=",".join(res["streaming"]))
    return out


def yes(ok: bool) -> str:
    return "yes" if ok else "NO"


def median_of(runs: list[dict]) -> dict:
    """One case's runs as one row: every figure the median over the runs that have it (a run's
    phase between the daemon's and the bridge's clocks, and the machine's load, differ per run)."""
    out = dict(runs[0])
    for k, v in runs[0].items():
        if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in ("rate", "command_rate"):
            vals = [r[k] for r in runs if np.isfinite(r[k])]
            out[k] = float(np.median(vals)) if vals else float("nan")
    out["runs"] = len(runs)
    return out


def tables(results: list[dict]) -> dict[str, list[dict]]:
    base = lambda r: {"mode": r["mode"], "control_hz": r["rate"], "raw_cmd_hz": r["command_rate"],  # noqa: E731
                      "runs": r.get("runs", 1), "sched": r["sched"], "load_1m": r["load_1m"]}
    jitter = [{**base(r), "ticks": r["ticks"], "raw_p50_us": r["raw_jitter_p50_us"], "raw_p99_us": r["raw_jitter_p99_us"],
               "start_p99_us": r["start_jitter_p99_us"], "p50_us": r["jitter_p50_us"], "p99_us": r["jitter_p99_us"],
               "max_us": r["jitter_max_us"], "overruns": r["overruns"], "late_p50_us": r["late_p50_us"],
               "late_p99_us": r["late_p99_us"], "tick_p50_us": r["tick_p50_us"], "tick_p99_us": r["tick_p99_us"],
               "tick_max_us": r["tick_max_us"],
               "goal_p99_lt_1ms": yes(r["jitter_p99_us"] < GOAL_JITTER_P99_US) if r["rate"] == 100.0 else "-"}
              for r in results]
    latency_rows = [{**base(r), "dvl_samples": r["dvl_samples"],
                     "a_ingest_p50_ms": r["ingest_p50_ms"], "a_ingest_p99_ms": r["ingest_p99_ms"],
                     "to_tick_p50_ms": r["tick_p50_ms"], "to_tick_p99_ms": r["tick_p99_ms"],
                     "b_raw_p50_ms": r["causal_p50_ms"], "b_raw_p99_ms": r["causal_p99_ms"],
                     "next_raw_p50_ms": r["next_raw_p50_ms"], "next_raw_p99_ms": r["next_raw_p99_ms"],
                     "goal_b_p99_lt_5ms": yes(r["causal_p99_ms"] < GOAL_LATENCY_P99_MS) if r["rate"] == 100.0 else "-"}
                    for r in results]
    cpu = [{**base(r), "wall_s": r["wall_s"], "process_pct": r["cpu_process_pct"],
            "main_thread_pct": r["cpu_main_thread_pct"], "control_tick_pct": r["cpu_control_tick_pct"],
            "plant_sim_pct": r["cpu_plant_sim_pct"], "raw_cmd_per_s": r["raw_per_s"], "zenoh_msgs": r["zenoh_msgs"],
            "mcap_bytes": r["mcap_bytes"], "streaming": r["streaming"],
            "goal_cpu": (f"{yes(r['cpu_process_pct'] < GOAL_CPU_PCT[r['mode']])} (< {GOAL_CPU_PCT[r['mode']]:g} %)"
                         if r["rate"] == 20.0 else "-")}
           for r in results]
    bridge = [{**base(r), "frames": r["bridge_frames"], "late_p50_ms": r["bridge_late_p50_ms"],
               "late_p99_ms": r["bridge_late_p99_ms"], "late_max_ms": r["bridge_late_max_ms"],
               **{f"{n}_p99_ms": r[f"{n}_late_p99_ms"] for n in TIMED},
               "goal_p99_lt_2ms": yes(r["bridge_late_p99_ms"] < GOAL_BRIDGE_LATE_P99_MS)}
              for r in results if r["mode"] == "hil"]
    return {"jitter": jitter, "latency": latency_rows, "cpu": cpu, "bridge_timing": bridge}


NOTES = [
    "emulated: the process also runs the 6-DoF simulator, the five device emulators and zenoh's threads;"
    " hil: the daemon alone (plus this bench's zenoh subscriber to sim/timing), auv hil in another process.",
    "jitter = |interval between on_tick hooks - period| (perf_counter); late_* = control_tick entry -"
    " its ticker deadline; tick_* = wall time of control_tick.",
    "a = DVL ensemble's last byte in the pty -> DvlSample through the navigator (measurement hook,"
    " after EKF update and zenoh/MCAP publish); hil: from when the bridge began writing it (its"
    " end stamp can come after the daemon, another process, has read it).",
    "to_tick = -> start of the first control tick after the ingest; b = -> the first RawCommand sent"
    " after that tick (the first carrying setpoints computed from the sample);",
    "next_raw = -> the first RawCommand sent after the ingest, whatever its setpoints.",
    "The DVL emulator and the control loop tick on one clock with commensurate periods, so within one run"
    " their phase is fixed: to_tick and b are nearly constant (p50 ~ p99) and another run can draw another"
    " phase in [0, control period] (emulated: one process; hil: two processes started apart).",
    "RawCommand goes out at the end of every control tick (ThrusterDriver.send_now writes it in the tick), and at least"
    " at the driver's command_rate as a keep-alive.",
    "process_pct = process_time / wall (all threads); main_thread_pct = the asyncio thread;"
    " control_tick_pct and plant_sim_pct are parts of it (thread_time).",
    "bridge_timing: per measurement frame of the bridge's AHRS, DVL and Micron, its last byte written -"
    " the deadline its emulator slept until (sim/timing), in the window.",
    "load_1m: the 1-minute load average at the end of the case's window (2 cores shared).",
    "sched: what the event loop thread ran under (hil: daemon / bridge): fifo N (--rt-priority,"
    " --bridge-rt-priority), other; + qos Nus: the daemon held a PM QoS CPU latency request"
    " (--cpu-latency-us; system-wide, so the bridge's CPUs too). docs/hil.md, Real-time settings.",
    "runs > 1 (--repeat): every figure of the row is the median over that many runs of the case.",
]


def strict(rows: list[dict]) -> list[dict]:
    """NaN / infinity (no samples) is not JSON: null."""
    return [{k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in r.items()} for r in rows]


# ------------------------------------------------------------------------------ lockstep speed

GOAL_X_REAL_TIME = 20.0
GOAL_STARTUP_S = 1.5
LOCKSTEP_CASES = {  # name: (auv arguments, then those of a full run, or of a --quick one)
    "wall-follow": (["scenario", "wall-follow", "--lockstep"], [], ["--duration", "20"]),
    "step": (["scenario", "step", "--lockstep"], [], []),
    "run": (["run", "--emulated", "--lockstep", "--no-zenoh", "--no-record"], ["--duration", "60"],
            ["--duration", "10"]),
}


def lockstep_child(argv: list[str], t_spawn: float) -> None:
    """In the measured process: run ``auv argv`` with the control tick timed; print one JSON line."""
    import contextlib
    import io

    from onboard.runtime.control import ControlLoop

    marks: dict = {"ticks": 0}
    orig = ControlLoop.tick

    def tick(self, t):
        if not marks["ticks"]:
            marks.update(cpu0=time.process_time(), wall0=time.time(), t0=t)
        marks["ticks"] += 1
        marks["t1"] = t
        return orig(self, t)

    ControlLoop.tick = tick
    from cli.app import run_app
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = run_app(argv)
    cpu = time.process_time()
    nan = float("nan")
    ticked = marks["ticks"] > 1
    sim_s = marks["t1"] - marks["t0"] if ticked else nan
    run_cpu = cpu - marks["cpu0"] if ticked else nan
    print(json.dumps({"rc": rc, "ticks": marks["ticks"], "sim_s": sim_s, "run_cpu_s": run_cpu,
                      "startup_cpu_s": marks.get("cpu0", nan), "startup_wall_s": marks.get("wall0", nan) - t_spawn,
                      "x_real_time": sim_s / run_cpu if ticked and run_cpu > 0 else nan}))


def lockstep_process(argv: list[str]) -> dict:
    p = subprocess.run([sys.executable, __file__, "--lockstep-child", json.dumps(argv), repr(time.time())],
                       cwd=ROOT, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    lines = p.stdout.strip().splitlines()
    if p.returncode != 0 or not lines:
        raise RuntimeError(f"auv {' '.join(argv)} failed: {p.stderr[-2000:]}")
    r = json.loads(lines[-1])
    if r["rc"] != 0:
        raise RuntimeError(f"auv {' '.join(argv)} exited {r['rc']}: {p.stderr[-2000:]}")
    return r


def lockstep_case(name: str, quick: bool, repeat: int) -> dict:
    """The best of ``repeat`` processes (the machine is shared: the least disturbed one), after a
    warm-up process of the case's quick form (gain cache, numba's cache for its kernels)."""
    args, full_args, quick_args = LOCKSTEP_CASES[name]
    lockstep_process(args + quick_args)
    argv = args + (quick_args if quick else full_args)
    runs = [lockstep_process(argv) for _ in range(repeat)]
    r = max(runs, key=lambda x: x["x_real_time"])
    r["startup_cpu_s"] = min(x["startup_cpu_s"] for x in runs)
    r["startup_wall_s"] = min(x["startup_wall_s"] for x in runs)
    goal = name != "run"
    return {"case": name, "command": "auv " + " ".join(argv), "ticks": r["ticks"], "sim_s": r["sim_s"],
            "run_cpu_s": r["run_cpu_s"], "x_real_time": r["x_real_time"],
            "goal_x_ge_20": yes(r["x_real_time"] >= GOAL_X_REAL_TIME) if goal else "-",
            "startup_cpu_s": r["startup_cpu_s"], "startup_wall_s": r["startup_wall_s"],
            "goal_startup_le_1_5s": yes(r["startup_cpu_s"] <= GOAL_STARTUP_S), "load_1m": os.getloadavg()[0]}


LOCKSTEP_NOTES = [
    "Per case: a warm-up process (its --quick form) fills the gain cache (onboard.gnc.control.gain_cache)"
    " and numba's cache, as on any machine after its first run; then `repeat` fresh processes, the best"
    " reported (x real time: the highest; start-up: the lowest), since the machine is shared.",
    "startup_cpu_s = process CPU (all threads) from the interpreter's start to the first control tick;"
    " startup_wall_s = wall time from the spawn to that tick (the machine is shared: wall > CPU).",
    "x_real_time = simulated s between the first and last control tick / process CPU s over the same"
    " span (per core: the whole stack runs on one thread in lockstep).",
]


def lockstep_main(args) -> None:
    repeat = args.repeat or (1 if args.quick else 3)
    rows = [dict(lockstep_case(name, args.quick, repeat), repeat=repeat) for name in LOCKSTEP_CASES]
    if args.json:
        print(json.dumps({"benchmark": "runtime-lockstep", "python": platform.python_version(),
                          "machine": platform.machine(),
                          "goals": {"x_real_time": GOAL_X_REAL_TIME, "startup_cpu_s": GOAL_STARTUP_S},
                          "lockstep": strict(rows), "notes": LOCKSTEP_NOTES}, allow_nan=False))
        return
    emit("lockstep speed (goal: >= 20x real time per core, start-up <= 1.5 s)", rows, False)
    emit("notes", [], False, notes=LOCKSTEP_NOTES)


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--lockstep-child":
        lockstep_child(json.loads(sys.argv[2]), float(sys.argv[3]))
        return
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--seconds", type=float, default=9.0, help="measured seconds per case")
    ap.add_argument("--warmup", type=float, default=2.5, help="seconds after the first tick before measuring")
    ap.add_argument("--mode", choices=("all", "emulated", "hil"), default="all")
    ap.add_argument("--quick", action="store_true", help="one 100 Hz case per mode (--lockstep: short runs)")
    ap.add_argument("--lockstep", action="store_true", help="the stack's speed in virtual time instead")
    ap.add_argument("--repeat", type=int, default=0, help="--lockstep: processes per case, the best reported "
                                                           "(default 3, --quick 1); real time: runs per case, "
                                                           "each figure the median over them (default 1)")
    ap.add_argument("--rt-priority", type=int, default=0, metavar="INT",
                    help="real time: SCHED_FIFO priority of the daemon's event loop thread "
                         "(runtime.realtime.priority; 0 = normal scheduling)")
    ap.add_argument("--cpu-latency-us", type=float, default=-1.0, metavar="US",
                    help="real time: the daemon's PM QoS CPU latency request (runtime.realtime.cpu_latency; "
                         "-1 = none, 0 = idle CPUs poll)")
    ap.add_argument("--bridge-rt-priority", type=int, default=0, metavar="INT",
                    help="hil: the same for auv hil (--rt-priority); on one small machine keep it 0 "
                         "(docs/hil.md, Timing)")
    args = ap.parse_args()
    if args.lockstep:
        if not 0 <= args.repeat <= 20:
            ap.error("--repeat must be in [1, 20] (0: the default)")
        lockstep_main(args)
        return
    # one line naming the first option out of range, its value and what is allowed (NaN fails each test)
    for flag, value, ok, allowed in (
            ("--seconds", args.seconds, 0 < args.seconds <= 3600, "(0, 3600]"),
            ("--warmup", args.warmup, 0 <= args.warmup <= 600, "[0, 600]"),
            ("--repeat", args.repeat, 0 <= args.repeat <= 20, "[1, 20] (0: 1)"),
            ("--rt-priority", args.rt_priority, 0 <= args.rt_priority <= 99, "[0, 99]"),
            ("--bridge-rt-priority", args.bridge_rt_priority, 0 <= args.bridge_rt_priority <= 99, "[0, 99]"),
            ("--cpu-latency-us", args.cpu_latency_us, args.cpu_latency_us == -1 or 0 <= args.cpu_latency_us <= 2e9,
             "-1 or [0, 2e9]")):
        if not ok:
            ap.error(f"{flag} = {value:g} is outside {allowed}")
    realtime = RealtimeConfig(priority=args.rt_priority,
                              cpu_latency=-1.0 if args.cpu_latency_us == -1 else args.cpu_latency_us * 1e-6)
    repeat = max(1, args.repeat)

    cfg = load_config(CONFIG)
    emulated = [(100.0, None)] if args.quick else [(10.0, None), (20.0, None), (50.0, None), (100.0, None),
                                                   (100.0, 100.0)]
    hil = [(100.0, None)] if args.quick else [(20.0, None), (100.0, None), (100.0, 100.0)]
    results = []
    if args.mode in ("all", "emulated"):
        for rate, cmd in emulated:
            results.append(median_of([analyse(run(lambda clock, r=rate, c=cmd: one_case(
                clock, cfg, r, args.warmup, args.seconds, c, realtime=realtime), lockstep=False),
                args.seconds)
                for _ in range(repeat)]))
    if args.mode in ("all", "hil"):
        for rate, cmd in hil:
            results.append(median_of([analyse(run_hil_case(rate, cmd, args.warmup, args.seconds,
                                                           realtime, args.bridge_rt_priority),
                                              args.seconds)
                                      for _ in range(repeat)]))
    t = tables(results)
    if args.json:
        print(json.dumps({"benchmark": "runtime", "python": platform.python_version(),
                          "machine": platform.machine(), "seconds": args.seconds,
                          "goals": {"jitter_p99_us_at_100hz": GOAL_JITTER_P99_US,
                                    "latency_p99_ms_at_100hz": GOAL_LATENCY_P99_MS,
                                    "cpu_pct_at_20hz": GOAL_CPU_PCT, "bridge_late_p99_ms": GOAL_BRIDGE_LATE_P99_MS},
                          **{k: strict(v) for k, v in t.items()}, "notes": NOTES}, allow_nan=False))
        return
    emit("control-loop period jitter, real time (goal: 100 Hz with p99 < 1 ms)", t["jitter"], False)
    emit("latency from a DVL ensemble's last byte on the pty (goal: b p99 < 5 ms at 100 Hz)", t["latency"], False)
    emit("CPU share, % of one core (goal at 20 Hz: < 30 % emulated, < 15 % hil)", t["cpu"], False)
    if t["bridge_timing"]:
        emit("auv hil: sensor output timing error, ms (goal: p99 < 2 ms)", t["bridge_timing"], False)
    emit("notes", [], False, notes=NOTES)


if __name__ == "__main__":
    main()
