"""The onboard daemon: drivers -> navigation -> arbiter -> control -> allocation -> thrusters.

One asyncio process composes the runtime's collaborators and sees only transports:

* :class:`~onboard.runtime.devices.DeviceSet`: one supervised driver per device, on the port
  the host gives (``ports``: the world's emulators in an emulated run) or the configured one;
* :class:`~onboard.runtime.control.ControlLoop`: the control tick at ``runtime.control_rate``;
* :class:`~onboard.runtime.commands.CommandSurface`: the ``cmd/*`` keys (a stop is never refused);
* :class:`~onboard.link.publisher.Publisher`: every message, stamped once, to in-process
  subscribers, zenoh and the MCAP recording;
* a health loop (``health/<device>``, ``health/recording``, ``health/commands``, safety, mission).

The daemon never imports or steps the simulator: whether a port is a real device, a pty of
``auv hil`` or an in-memory pipe of the world in the same loop is invisible here.

Lifecycle: :meth:`run` opens the recording and zenoh, starts the drivers, the components
(perception, guidance: objects with ``start(daemon)``), the mission, control and health, and
returns a summary when the duration is over or :meth:`stop` is called (SIGINT/SIGTERM with
``install_signals``). Shutdown zeroes the thrusters first, then closes everything.
"""

from __future__ import annotations

import asyncio
import logging
import signal
from pathlib import Path
from typing import Any, Callable, Mapping

from common import sdnotify
from common.clock import LOCKSTEP_EPOCH_NS, Clock, epoch_ns
from common.mcaplog import BackgroundRecorder, McapRecorder
from common.realtime import RealtimeState, enter_realtime
from messages.base import payload
from messages.health import CommandHealth, RecordingHealth
from messages.raw import RawChunk
from messages.thrusters import EscState, ThrusterEscs
from onboard.gnc.arbiter import Arbiter
from onboard.gnc.navigation import Navigator
from onboard.gnc.safety import SafetySupervisor
from onboard.link.publisher import Publisher
from onboard.missions.base import Mission
from onboard.runtime.commands import CommandSurface
from onboard.runtime.config import DaemonConfig
from onboard.runtime.control import ControlLoop
from onboard.runtime.devices import DeviceSet
from onboard.runtime.limits import CommandLimits
from vehicle.model import VehicleModel

log = logging.getLogger(__name__)


class Daemon:
    def __init__(self, cfg: DaemonConfig, clock: Clock, *, ports: Mapping[str, str] | None = None,
                 record: str | Path | None = None, zenoh: bool = True, controller: str | None = None,
                 mission: Mission | None = None):
        """``ports``: device -> port string, overriding the config's (the host's emulators);
        ValueError (one line per device) when a device that runs has no usable port."""
        from onboard.gnc.control.runtime import build_controller

        self.cfg, self.clock = cfg, clock
        rt = cfg.runtime
        self.rate = rt.runtime.control_rate
        self.period = 1.0 / self.rate
        self.ttl = rt.runtime.request_ttl_periods * self.period
        self.vehicle = cfg.vehicle
        self.model = VehicleModel(self.vehicle)
        self.arbiter = Arbiter(default_ttl=self.ttl)
        self.safety = SafetySupervisor(rt.safety)
        m = self.vehicle.sensors
        self.navigator = Navigator(rt.navigation, m.dvl, m.depth, m.ahrs)
        self.mission = mission or Mission()
        self.record_path = Path(record) if record else None
        self.seed = rt.runtime.seed       # the host's (the emulated world's) when it has its own
        self.use_zenoh = zenoh
        self.publisher = Publisher(clock, self.vehicle.vehicle.id)
        self.devices = DeviceSet(cfg, clock, ports or {}, self.publish_lazy, self.navigator,
                                 opener_for=self._recording_opener if rt.recording.raw_bytes else None)
        name = controller or rt.runtime.controller
        self.control = ControlLoop(self, build_controller(name, self.model, self.rate, rt.control), name)
        start = (cfg.environment.start.north, cfg.environment.start.east)
        self.commands = CommandSurface(self, CommandLimits.from_config(
            self.model, self.control.controller.config, rt.safety, start))
        self.bus = None
        self.heartbeat_t: float | None = None
        self.started_at = 0.0
        self.components: list[Any] = []  # objects with start(daemon); started before control
        self.ready = asyncio.Event()      # set once drivers and the control loop are running
        self.tick_errors = 0
        self.realtime: RealtimeState | None = None   # real time: what the loop thread was granted
        self._tasks: list[asyncio.Task] = []
        self._stop = asyncio.Event()

    # ---- what components and hosts use -------------------------------------------------------

    def publish(self, suffix: str, payload: dict, zenoh: bool = True) -> None:
        self.publisher.publish(suffix, payload, zenoh)

    def publish_lazy(self, suffix: str, make: Callable[[], dict], zenoh: bool = True) -> None:
        self.publisher.publish_lazy(suffix, make, zenoh)

    def subscribe_topic(self, suffix: str, cb: Callable[[dict], None], remote: bool = False) -> None:
        self.publisher.subscribe(suffix, cb, remote)

    @property
    def drivers(self) -> dict[str, Any]:
        return self.devices.drivers

    @property
    def thrusters(self):
        return self.devices.thrusters

    @property
    def measurement_hooks(self) -> list:
        return self.devices.measurement_hooks

    @property
    def on_tick(self) -> list:
        return self.control.on_tick

    @property
    def last_nav(self):
        return self.control.last_nav

    @property
    def last_decision(self):
        return self.control.last_decision

    @property
    def setpoints(self):
        return self.control.setpoints

    def _recording_opener(self, device: str):
        """Open the port as usual, and record every chunk read and written to ``raw/<device>``."""
        from drivers.transport.stream import TappedTransport, open_stream

        daemon = self

        class RawTopic:  # the tap interface of TappedTransport, onto the recording
            def record(self, direction: bytes, data: bytes) -> None:
                daemon.publish(f"raw/{device}", payload(RawChunk("rx" if direction == b"R" else "tx", data.hex())),
                               zenoh=False)

            def close(self) -> None:
                pass

        async def opener(port, **kw):
            return TappedTransport(await open_stream(port, **kw), RawTopic())
        return opener

    def _spawn(self, coro, name: str) -> asyncio.Task:
        t = asyncio.create_task(coro, name=name)
        self._tasks.append(t)
        return t

    # ---- loops -------------------------------------------------------------------------------

    async def _control_loop(self) -> None:
        tk = self.clock.ticker(self.period, precise=True)
        if not self.clock.lockstep and self.cfg.runtime.runtime.align_to_dvl and "dvl" in self.devices.drivers:
            self.control.ticker = tk
            self.devices.measurement_hooks.append(
                lambda name, m: self.control.align(self.clock.now()) if name == "dvl" else None)
        async for _k, t in tk:
            if self._stop.is_set():
                return
            try:
                self.control.tick(t)
            except Exception:
                self.tick_errors += 1
                if self.tick_errors <= 3:
                    log.exception("control tick failed: thrusters to zero")
                self.control.zero_now()
            self.overruns = tk.stats.overruns

    async def _health_loop(self) -> None:
        """The health records at ``health_rate``, one message per loop turn: building them all at
        once would hold the loop for milliseconds, past a control deadline."""
        async for _k, t in self.clock.ticker(1.0 / self.cfg.runtime.runtime.health_rate):
            for name in self.devices.drivers:
                self.publish(f"health/{name}", self.devices.health_of(name))
                await asyncio.sleep(0)
            rec = self.publisher.recording_health()
            if rec is not None:
                self.publish("health/recording", payload(RecordingHealth(**rec)))
            if self.bus is not None:
                self.publish("health/commands", self._command_health(t))
            await asyncio.sleep(0)
            self.publish("safety/state", self.safety.state())
            self.publish("mission/state", self.mission.state())
            await asyncio.sleep(0)
            if self.thrusters is not None:
                escs = {str(k): EscState(**v) for k, v in self.thrusters.esc_states().items()}
                self.publish("thrusters/esc", payload(ThrusterEscs(t, escs)))

    def _command_health(self, t: float) -> dict:
        """The command surface in the health shape: refusals are visible, not a fault."""
        rej = self.bus.rejects()
        return payload(CommandHealth(
            t=t, device="commands", state="ok", healthy=True,
            counters={"accepted": self.commands.accepted, "rejected": sum(n for r in rej.values() for n in r.values())},
            rejected=rej, framer={}, last_error=None))

    # ---- lifecycle ---------------------------------------------------------------------------

    def stop(self) -> None:
        self._stop.set()

    async def _open_links(self) -> None:
        if self.record_path is not None:
            rc = self.cfg.runtime.recording
            try:
                rec = McapRecorder(self.record_path, chunk_size=rc.chunk_size, flush_interval=rc.flush_interval,
                                   epoch_ns=epoch_ns(self.clock))
                rec.metadata("auv.run", self.run_metadata(rec.epoch_ns))
                if not self.clock.lockstep:  # chunk compression off the control loop's thread
                    rec = BackgroundRecorder(rec)
            except OSError as e:  # unwritable log directory: the vehicle still runs, without a recording
                rec = McapRecorder.unavailable(self.record_path, e)
            self.publisher.set_recorder(rec)
            if rc.foxglove:
                from vehicle.scene import SceneBuilder
                tank = self.cfg.environment.tank
                self.publisher.scene = SceneBuilder(self.vehicle, tank.walls, tank.depth)
        if self.use_zenoh:
            from onboard.link.bus import Bus
            self.bus = await Bus.open(self.cfg.runtime.zenoh, self.vehicle.vehicle.id)
            self.publisher.bus = self.bus
            self.commands.attach(self.bus)

    def run_metadata(self, epoch: int) -> dict[str, str]:
        """The recording's ``auv.run`` metadata: what reproduces a lockstep run (seed, config
        hash), where it starts (``start_time_ns``, ns since the Unix epoch) and the offset of its
        clock (log time = ``clock_offset_ns`` + the clock's time, which the payloads carry)."""
        import dataclasses
        import hashlib
        import json

        blob = json.dumps(dataclasses.asdict(self.cfg), sort_keys=True, default=repr).encode()
        return {"vehicle_id": self.vehicle.vehicle.id, "seed": str(self.seed), "clock_offset_ns": str(epoch),
                "config_sha256": hashlib.sha256(blob).hexdigest(),
                "clock": "lockstep" if self.clock.lockstep else "realtime",
                "start_time_ns": str(epoch + int(round(self.clock.now() * 1e9))),
                "epoch": (f"lockstep: virtual time 0 = {LOCKSTEP_EPOCH_NS} ns (2026-01-01T00:00:00Z)"
                          if self.clock.lockstep else "realtime: the wall clock at the start (ns since 1970)")}

    async def run(self, duration: float | None = None, install_signals: bool = False) -> dict:
        self.overruns = 0
        await self._open_links()
        for name in self.devices.drivers:
            self._spawn(self.devices.supervise(name, self._stop), f"drv-{name}")
        # The launch position: the environment's start pose (surveyed); the EKF has no absolute
        # position sensor underwater.
        env = self.cfg.environment
        self.navigator.reset_position(env.start.north, env.start.east, std=0.1)
        self.started_at = self.clock.now()
        for comp in self.components:
            comp.start(self)
        self.mission.start(self.started_at)
        self._spawn(self._control_loop(), "control")
        self._spawn(self._health_loop(), "health")
        self.ready.set()
        watchdog = self._notify_ready()
        if not self.clock.lockstep:
            self.realtime = enter_realtime(self.cfg.runtime.runtime.realtime, log)
        if install_signals:
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, self.stop)
        try:
            stopper = asyncio.ensure_future(self._stop.wait())
            await asyncio.wait([stopper], timeout=duration)
            stopper.cancel()
        finally:
            if watchdog is not None:
                watchdog.stop()
            sdnotify.notify("STOPPING=1")
            await self.shutdown()
        return self.summary()

    def _notify_ready(self) -> "sdnotify.Watchdog | None":
        """systemd (``Type=notify``): READY=1 now, then WATCHDOG=1 pings while the control loop
        ticks (``WatchdogSec=``); nothing outside systemd."""
        sdnotify.notify("READY=1")
        period = sdnotify.watchdog_period()
        if period is None:
            return None
        last = {"ticks": -1}

        def alive() -> bool:   # the control loop ticked since the last ping
            ticks = self.control.ticks
            moved, last["ticks"] = ticks != last["ticks"], ticks
            return moved
        return sdnotify.Watchdog(period, alive).start()

    async def shutdown(self) -> None:
        # thrusters to zero first: RawCommand zeros go out before anything is torn down
        self.control.zero_now()
        self.publish("thrusters/setpoints", self.control.setpoints_message(self.clock.now(), shutdown=True))
        self.devices.stop()
        drv_tasks = [t for t in self._tasks if t.get_name().startswith("drv-")]
        if drv_tasks:
            await asyncio.wait(drv_tasks, timeout=2.0)
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self.bus is not None:
            await self.bus.close()
        if self.publisher.recorder is not None:
            self.publisher.recorder.close()
        if self.realtime is not None:
            self.realtime.close()

    def summary(self) -> dict:
        nav = self.control.last_nav
        out: dict[str, Any] = {"ticks": self.control.ticks, "overruns": self.overruns,
                               "tick_errors": self.tick_errors, "publish_errors": self.publisher.publish_errors,
                               "driver_crashes": dict(self.devices.crashes),
                               "safety": self.safety.state(), "mission": self.mission.state(),
                               "health": self.devices.health()}
        if self.publisher.recorder is not None:
            out["recording"] = self.publisher.recorder.stats()
        if nav is not None:
            out["nav"] = nav.to_json()
        if self.realtime is not None:
            out["realtime"] = self.realtime.to_json()
        return out


__all__ = ["Daemon"]
