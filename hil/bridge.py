"""``auv hil``: the simulated Girona500 as its own real-time process, seen only through its ports.

The bridge runs the :class:`world.World` (simulator, the five device emulators, the fault
schedule) on the real clock and serves each device as its config says: a pty (default, with a
stable link per device), a TCP port, a real serial device, or the ESC bank on its own socketcand
server or a socketcan adapter. Thrust comes only from the DroneCAN RawCommand frames the ESC
bank receives; each ESC cuts its output by itself when commands stop (``command_timeout``).

Its own zenoh session (peer, scouting off, its own listen endpoint, under ``auv/<id>/``):

* out: ``sim/truth`` (ground truth at ``truth_rate``), ``faults/injected``, ``sim/esc`` (the ESC
  bank: applied setpoint, rpm, armed, per ESC) and ``sim/timing`` (the sensor output stamps of
  the last period: when each measurement frame's last byte was written, and how late);
* in: ``cmd/fault`` for its devices, with the daemon's rules: the link's identity and time-stamp
  checks (:class:`onboard.link.bus.Bus`) and the sequence-number replay guard
  (:class:`onboard.link.replay.ReplayGuard`), refusals counted and answered with the reason.

Everything it publishes is also recorded to MCAP when a recording path is given.

Lifecycle: :meth:`start` takes the link directory, opens the recording and zenoh, starts the
world and refreshes the links; it returns the ports. :meth:`run` returns a summary when the
duration is over or :meth:`stop` is called (SIGINT / SIGTERM in ``auv hil``).
"""

from __future__ import annotations

import asyncio
import logging
from pathlib import Path
from typing import Any

from common.clock import epoch_ns
from common.mcaplog import BackgroundRecorder, McapRecorder
from common.realtime import RealtimeState, enter_realtime
from drivers.registry import DRIVERS
from hil.config import Loaded
from hil.links import LinkDir
from hil.timing import DeadlineClock, OutputTiming
from messages.base import payload
from messages.commands import FaultCmd
from messages.sim import DeviceTiming, EmulatedEsc, SimEsc, SimTiming
from onboard.link.bus import Bus
from onboard.link.publisher import Publisher
from onboard.link.replay import ReplayGuard
from world.world import World

log = logging.getLogger(__name__)


class Bridge:
    def __init__(self, loaded: Loaded, *, record: str | Path | None = None, link_dir: str | Path | None = None):
        cfg = loaded.config
        self.loaded = loaded
        self.clock = DeadlineClock()
        faults = cfg.faults.schedule if cfg.faults.enabled else ()
        self.world = World(loaded.vehicle, loaded.environment, self.clock, emulators=loaded.emulators(),
                           seed=cfg.bridge.seed, truth_rate=cfg.bridge.truth_rate, faults=faults,
                           hold_until_commanded=cfg.bridge.hold_until_commanded)
        self.vehicle_id = loaded.vehicle.vehicle.id
        self.publisher = Publisher(self.clock, self.vehicle_id)
        self.replay = ReplayGuard()
        self.record_path = Path(record) if record else None
        self.links = LinkDir(link_dir) if link_dir else None
        self.timing = OutputTiming(self.clock)
        for name, emu in self.world.emulators.items():
            if DRIVERS[name].medium == "serial":
                self.timing.attach(emu)
        self.bus: Bus | None = None
        self.ports: dict[str, str] = {}   # device -> what the world serves (pty path, socket://, ...)
        self.faults_accepted = 0
        self.realtime: RealtimeState | None = None
        self.started_at: float | None = None
        self._tasks: list[asyncio.Task] = []
        self._stop = asyncio.Event()
        self._stopped_by = "duration"

    # ---- lifecycle ---------------------------------------------------------------------------

    def stop(self, why: str = "stop") -> None:
        self._stopped_by = why
        self._stop.set()

    async def start(self) -> dict[str, str]:
        """Take the link directory, open the recording and zenoh, serve the devices; returns
        each served device's port as the daemon opens it on this machine (a pty's stable link)."""
        if self.links is not None:
            self.links.acquire()
        if self.record_path is not None:
            rec = McapRecorder(self.record_path, epoch_ns=epoch_ns(self.clock))
            rec.metadata("auv.run", {"vehicle_id": self.vehicle_id, "clock": "realtime", "role": "hil bridge",
                                     "clock_offset_ns": rec.epoch_ns,
                                     "start_time_ns": rec.epoch_ns + int(round(self.clock.now() * 1e9))})
            self.publisher.set_recorder(BackgroundRecorder(rec))
        self.bus = await Bus.open(self.loaded.config.zenoh.session_config(), self.vehicle_id)
        self.publisher.bus = self.bus
        self.bus.queryable("cmd/fault", FaultCmd, self._on_fault)
        self.world.publish = self.publisher.publish
        self.ports = await self.world.start(self.loaded.serve())
        if self.links is not None:
            for name, d in self.loaded.config.devices.items():
                if d.serve == "pty" and name in self.ports:
                    self.links.link(name, self.ports[name])
        self.started_at = self.clock.now()
        b = self.loaded.config.bridge
        if b.esc_rate > 0 and "thrusters" in self.world.emulators:
            self._spawn(self._every(1.0 / b.esc_rate, self._publish_esc), "hil-esc")
        if b.timing_rate > 0:
            self._spawn(self._every(1.0 / b.timing_rate, self._publish_timing), "hil-timing")
        return self.daemon_ports()

    def daemon_ports(self) -> dict[str, str]:
        links = self.links.links if self.links is not None else {}
        return {name: links.get(name, port) for name, port in self.ports.items()}

    async def run(self, duration: float | None = None) -> dict[str, Any]:
        """Serve until :meth:`stop` or ``duration`` (None: no limit); then shut down."""
        self.realtime = enter_realtime(self.loaded.config.bridge.realtime, log)
        try:
            async with asyncio.timeout(duration):
                await self._stop.wait()
        except TimeoutError:
            pass
        finally:
            await self.shutdown()
        return self.summary()

    async def shutdown(self) -> None:
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        await self.world.stop()
        if self.bus is not None:
            await self.bus.close()
        if self.publisher.recorder is not None:
            self.publisher.recorder.close()
        if self.links is not None:
            self.links.release()
        if self.realtime is not None:
            self.realtime.close()

    def _spawn(self, coro, name: str) -> None:
        self._tasks.append(asyncio.create_task(coro, name=name))

    # ---- zenoh -------------------------------------------------------------------------------

    async def _on_fault(self, m: FaultCmd) -> dict:
        self.replay.check("fault", m)  # ValueError: the link answers {"ok": false, "error": ...}
        ack = await self.world.fault_command(m)
        self.faults_accepted += 1
        return ack

    async def _every(self, period: float, fn) -> None:
        async for _k, _t in self.clock.ticker(period):
            fn()

    def _publish_esc(self) -> None:
        state = self.world.esc_state()
        if state is not None:
            self.publisher.publish("sim/esc", payload(SimEsc(state["t"], [EmulatedEsc(**e) for e in state["escs"]],
                                                             state["command_timeouts"])))

    def _publish_timing(self) -> None:
        devices = {n: DeviceTiming(**d) for n, d in self.timing.drain().items()}
        self.publisher.publish("sim/timing", payload(SimTiming(self.clock.now(), devices)))

    # ---- report ------------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        rec = self.publisher.recorder
        up = self.clock.now() - self.started_at if self.started_at is not None else 0.0
        return {"stopped_by": self._stopped_by, "uptime_s": up, "truth": self.world.truth(),
                "faults_accepted": self.faults_accepted,
                "commands_rejected": self.bus.rejects() if self.bus is not None else {},
                "publish_errors": self.publisher.publish_errors, "timing": self.timing.summary(),
                "emulators": self.world.counters(), "recording": rec.stats() if rec is not None else None,
                "realtime": self.realtime.to_json() if self.realtime is not None else None}
