"""Thruster driver: DroneCAN (UAVCAN v0) ESCs on a CAN bus (protocols.md §6).

The driver is the bus master of the ESC bank. It owns:

* the **RawCommand** ``uavcan.equipment.esc.RawCommand`` (1030) from our node id, written by
  the control tick itself (``send_now``: synchronously, so the command leaves at the end of the
  tick, not one loop iteration later) whenever the transport takes it at once, else by the
  **tx task**; the tx task also sends it, as a keep-alive, whenever none went out for
  1/``command_rate`` s plus a grace (1 ms; 5 % of the period above 50 Hz), so a keep-alive
  never doubles a tick due at the same instant (one RawCommand per tick); transfer ids
  incrementing mod 32, each carrying the latest
  :meth:`ThrusterDriver.set_setpoints` (one normalised setpoint per ESC in COLA2 order, clipped
  to [-1, 1], NaN -> 0, mapped to int14 +-8191 by the codec). Every command, on either path,
  first checks for silent ESCs, so the silence detection is as exact as the command period.
* an **rx task** feeding every frame to a :class:`TransferReassembler` and publishing
  :class:`EscStatusSample` (1034) and :class:`NodeStatusSample` (341) to the subscribers. It
  yields to the event loop after each transfer, so a burst of frames never holds the loop.

Per-ESC state (``esc_states()``): an ESC is *online* once any transfer from its node id has
arrived, and goes *offline* after ``esc_silent_timeout`` s of silence (DroneCAN: a node silent
for 3 s is offline); each transition is published as :class:`EscOnline`. An ESC never heard is
flagged offline ``esc_silent_timeout`` after the session opened.

``health()`` is healthy when the bus is open, every ESC is online, reports no ERROR/CRITICAL
health and reports the esc_index its node id is configured for. ``stop()`` makes ``run()`` send
``stop_repeats`` zero commands (one command period apart) before closing the bus.

The transport is :class:`drivers.transport.CanTransport`, opened with ``await
CanTransport.open(port, clock, timeout=open_timeout)``, which never blocks the event loop: a
socketcand server that accepts and never answers, or a CAN adapter whose open hangs, is a
connect failure after ``open_timeout`` (counted, ``last_error`` says why, state DISCONNECTED)
and is retried with exponential backoff, like a refused connection. A closed transport (the
socketcand server went away: detected by the rx task's end of stream or the next send)
reconnects the same way. ``run()`` never raises for a port that cannot be opened.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from dataclasses import dataclass
from typing import Any, Awaitable, Callable, Sequence

from common.clock import Clock
from common.tomlconf import q
from drivers.base import Backoff, DriverCounters, DriverHealth, DriverLifecycle, DriverState
from messages.sensors import EscOnline, EscStatusSample, NodeStatusSample
from drivers.thrusters.dronecan_codec import (
    CanFrame,
    EscStatus,
    NodeStatus,
    RawCommand,
    Received,
    TransferReassembler,
    encode,
)
from drivers.transport.can import CanTransport, parse_can_port
from drivers.transport.stream import PortError, TransportClosed

log = logging.getLogger(__name__)

# s: a keep-alive waits this long past its period for a control tick due at the same instant
KEEPALIVE_GRACE = 0.001
HEALTH_NAMES = {0: "ok", 1: "warning", 2: "error", 3: "critical"}
MODE_NAMES = {0: "operational", 1: "initialization", 2: "maintenance", 3: "software_update",
              7: "offline"}


def health_name(h: int) -> str:
    return HEALTH_NAMES.get(h, f"health_{h}")


def mode_name(m: int) -> str:
    return MODE_NAMES.get(m, f"mode_{m}")


@dataclass(frozen=True, kw_only=True)
class ThrusterConfig:
    node_id: int = q(10, min=1, max=127, doc="our DroneCAN node id (source of RawCommand)")
    esc_node_ids: tuple[int, ...] = q((20, 21, 22, 23, 24), length=(1, 20), min=1, max=127,
                                      doc="ESC node ids; position k = esc_index k (COLA2 order: "
                                          "surge port, surge stbd, heave bow, heave stern, sway)")
    command_rate: float = q(20.0, unit="Hz", min=1.0, max=500.0, doc="RawCommand rate")
    priority: int = q(16, min=0, max=31, doc="CAN priority of RawCommand (0 highest)")
    esc_silent_timeout: float = q(3.0, unit="s", min=0.05, max=60.0,
                                  doc="an ESC silent this long is offline")
    setpoint_timeout: float = q(0.0, unit="s", min=0.0, max=60.0,
                                doc="command zeros when set_setpoints() was not called for this "
                                    "long; 0 = hold the last setpoints")
    stop_repeats: int = q(3, min=0, max=100, doc="zero commands sent by stop() before closing")
    reassembly_timeout: float = q(1.0, unit="s", min=0.01, max=10.0,
                                  doc="an incomplete multi-frame transfer is dropped after this")
    open_timeout: float = q(3.0, unit="s", min=0.1, max=60.0,
                            doc="connect and socketcand handshake, or CAN adapter open, within this")
    reconnect_initial: float = q(0.5, unit="s", min=0.01, max=60.0)
    reconnect_max: float = q(8.0, unit="s", min=0.01, max=600.0)

    def __post_init__(self) -> None:
        ids = list(self.esc_node_ids)
        if len(set(ids)) != len(ids):
            raise ValueError(f"esc_node_ids must be unique: {ids}")
        if self.node_id in ids:
            raise ValueError(f"node_id {self.node_id} is also an ESC node id")


@dataclass
class ThrusterCounters(DriverCounters):
    commands_sent: int = 0          # RawCommand transfers
    command_frames: int = 0
    send_failures: int = 0
    esc_offline_events: int = 0
    esc_online_events: int = 0
    status_received: int = 0
    node_status_received: int = 0
    foreign_transfers: int = 0      # from nodes that are not our ESCs (another master's commands...)
    esc_index_mismatches: int = 0   # Status whose esc_index differs from the node's configured one


@dataclass
class EscState:
    node_id: int
    esc_index: int
    online: bool | None = None      # None: not heard yet, not yet timed out
    last_heard: float | None = None
    last_status: EscStatusSample | None = None
    last_node_status: NodeStatusSample | None = None
    offline_events: int = 0
    index_ok: bool = True

    @property
    def health(self) -> str | None:
        return None if self.last_node_status is None else self.last_node_status.health

    @property
    def mode(self) -> str | None:
        return None if self.last_node_status is None else self.last_node_status.mode

    def healthy(self) -> bool:
        return bool(self.online) and self.index_ok and self.health not in ("error", "critical")

    def to_dict(self, now: float) -> dict[str, Any]:
        return {
            "node_id": self.node_id,
            "esc_index": self.esc_index,
            "online": bool(self.online),
            "heard": self.last_heard is not None,
            "age_s": None if self.last_heard is None else now - self.last_heard,
            "last_status": self.last_status,
            "last_node_status": self.last_node_status,
            "health": self.health,
            "mode": self.mode,
            "offline_events": self.offline_events,
            "index_ok": self.index_ok,
            "healthy": self.healthy(),
        }


class ThrusterDriver(DriverLifecycle):
    """Commands the ESC bank and monitors it. ``await run()`` until ``stop()``."""

    device = "thrusters"

    def __init__(self, port: str, clock: Clock, cfg: ThrusterConfig | None = None, *,
                 backoff: Backoff | None = None,
                 transport_factory: Callable[..., Awaitable[Any]] = CanTransport.open):
        self.port = port
        self.spec = parse_can_port(port)  # a bad port string fails here, not in a retry loop
        self.clock = clock
        self.cfg = cfg or ThrusterConfig()
        self.backoff = backoff or Backoff(self.cfg.reconnect_initial, self.cfg.reconnect_max)
        self._factory = transport_factory
        self._init_lifecycle()
        self.counters = ThrusterCounters()
        self.reassembler = TransferReassembler(timeout=self.cfg.reassembly_timeout)
        self.transport: Any = None
        self.last_error: str | None = None
        self.last_measurement_t: float | None = None
        n = len(self.cfg.esc_node_ids)
        self._kick = asyncio.Event()  # set_setpoints -> send now
        self._last_sent: float | None = None  # when the last RawCommand went out (either path)
        self._tx_busy = False  # the tx task is between the frames of a transfer
        self._setpoints: tuple[float, ...] = (0.0,) * n
        self._setpoints_t: float | None = None
        self._tid = 0
        self._index_of = {nid: k for k, nid in enumerate(self.cfg.esc_node_ids)}
        self._escs = [EscState(nid, k) for k, nid in enumerate(self.cfg.esc_node_ids)]
        self._session_t0 = 0.0

    # ---- public ------------------------------------------------------------------------------

    @property
    def n_escs(self) -> int:
        return len(self._escs)

    def set_setpoints(self, s: Sequence[float]) -> None:
        """Normalised thrust per ESC (COLA2 order), clipped to [-1, 1]; NaN commands 0."""
        vals = [float(x) for x in s]
        if len(vals) != self.n_escs:
            raise ValueError(f"expected {self.n_escs} setpoints, got {len(vals)}")
        new = tuple(0.0 if math.isnan(x) else max(-1.0, min(1.0, x)) for x in vals)
        changed = new != self._setpoints
        self._setpoints = new
        self._setpoints_t = self.clock.now()
        if changed:
            self._kick.set()  # send now: a RawCommand should not wait for the keep-alive tick

    def send_now(self) -> None:
        """Send a RawCommand at once (the control tick calls this after set_setpoints): written
        here when the transport takes every frame without waiting and the tx task is not in the
        middle of a transfer; otherwise the tx task sends it (and finds any transport error)."""
        tr = self.transport
        if (tr is None or self._tx_busy or self.state not in (DriverState.STREAMING, DriverState.DEGRADED)
                or not hasattr(tr, "send_nowait")):
            self._kick.set()
            return
        self._check_silence(self.clock.now())
        msg = RawCommand.from_setpoints(self.commanded())
        frames = encode(msg, self.cfg.node_id, self._tid, self.cfg.priority)
        try:
            if not tr.send_nowait([(f.can_id, f.data, True) for f in frames]):
                self._kick.set()
                return
        except TransportClosed as e:
            self.last_error = f"send: {e or 'transport closed'}"
            self._kick.set()  # the tx task meets the error and ends the session
            return
        self._kick.clear()  # set_setpoints' request is served: no second command from the tx task
        self._sent(frames)

    def _sent(self, frames) -> None:
        self._tid = (self._tid + 1) & 0x1F
        for f in frames:
            self.counters.command_frames += 1
            self.counters.bytes_written += len(f.data)
        self.counters.commands_sent += 1
        self._last_sent = self.clock.now()

    @property
    def setpoints(self) -> tuple[float, ...]:
        return self._setpoints

    def commanded(self) -> tuple[float, ...]:
        """What the next RawCommand carries (zeros once the setpoints went stale)."""
        to = self.cfg.setpoint_timeout
        if to > 0 and (self._setpoints_t is None or self.clock.now() - self._setpoints_t > to):
            return (0.0,) * self.n_escs
        return self._setpoints

    def stop(self) -> None:
        """Ask ``run()`` to send zero setpoints a few times, close the bus and return."""
        self._stop.set()

    def esc_states(self) -> dict[int, dict[str, Any]]:
        now = self.clock.now()
        return {e.esc_index: e.to_dict(now) for e in self._escs}

    def health(self) -> DriverHealth:
        now = self.clock.now()
        age = None if self.last_measurement_t is None else now - self.last_measurement_t
        open_ = self.transport is not None and not getattr(self.transport, "closed", False)
        healthy = open_ and self.state in (DriverState.STREAMING,) and all(e.healthy() for e in self._escs)
        st = self.reassembler.stats
        counters = dict(self.counters.__dict__)
        counters.update(frames=st.frames, transfers=st.transfers, bad_crc=st.bad_crc)
        return DriverHealth(device=self.device, port=self.port, state=self.state.value,
                            healthy=healthy, age_s=age, counters=counters,
                            framer=st.as_dict(), last_error=self.last_error)

    async def run(self) -> None:
        """Open the bus, command and monitor; reconnect until ``stop()``."""
        # any open failure is a counted connect failure: never out of run()
        opened = self._connections(lambda: self._factory(self.port, self.clock, timeout=self.cfg.open_timeout),
                                   (Exception,))
        try:
            async with contextlib.aclosing(opened):
                async for tr in opened:
                    await self._session(tr)
        finally:
            await self._close_transport()
            self._set_state(DriverState.STOPPED)

    # ---- internals ---------------------------------------------------------------------------

    async def _session(self, tr) -> None:
        self.transport = tr
        self.reassembler.reset()
        self._session_t0 = self.clock.now()
        self._set_state(DriverState.STREAMING)
        self.backoff.reset()
        tx = asyncio.create_task(self._tx_loop(tr), name="thrusters-tx")
        rx = asyncio.create_task(self._rx_loop(tr), name="thrusters-rx")
        stopper = asyncio.ensure_future(self._stop.wait())
        try:
            done, _ = await asyncio.wait([tx, rx, stopper], return_when=asyncio.FIRST_COMPLETED)
            for t in (tx, rx):
                if t in done and not t.cancelled():
                    exc = t.exception()
                    self.last_error = f"{type(exc).__name__}: {exc}" if exc else "task ended"
            if self._stop.is_set():
                tx.cancel()
                await _quiet(tx)
                await self._send_zeros(tr)
        finally:
            stopper.cancel()
            for t in (tx, rx):
                t.cancel()
                await _quiet(t)
            await self._close_transport()
            if not self._stop.is_set():
                self._set_state(DriverState.DISCONNECTED)

    async def _send_command(self, tr, setpoints: Sequence[float]) -> None:
        msg = RawCommand.from_setpoints(setpoints)
        frames = encode(msg, self.cfg.node_id, self._tid, self.cfg.priority)
        self._tx_busy = True
        try:
            for f in frames:
                await tr.send(f.can_id, f.data, True)
        finally:
            self._tx_busy = False
        self._sent(frames)

    async def _send_zeros(self, tr) -> None:
        period = 1.0 / self.cfg.command_rate
        zeros = (0.0,) * self.n_escs
        self._setpoints = zeros
        for k in range(self.cfg.stop_repeats):
            if k:
                await self.clock.sleep(period)
            try:
                await self._send_command(tr, zeros)
            except TransportClosed as e:
                self.counters.send_failures += 1
                self.last_error = f"stop: {e}"
                return

    async def _tx_loop(self, tr) -> None:
        """Send on every change of the setpoints (the control tick), and at least every
        1/command_rate (plus a grace) as a keep-alive, so the ESCs' command timeout never trips
        while we run. The grace lets a control tick due at the same instant as the keep-alive
        (lockstep: exactly; real time: within the timer's precision) send the only RawCommand,
        instead of a keep-alive followed by the tick's command."""
        period = 1.0 / self.cfg.command_rate + min(KEEPALIVE_GRACE, 0.05 / self.cfg.command_rate)
        self._kick.clear()  # this first command carries the latest setpoints already
        await self._send_command(tr, self.commanded())
        while True:
            # the keep-alive is due ``period`` after the last command of either path (set by the
            # session's first command above; a tick that sent synchronously meanwhile moves it);
            # ``now < due`` and ``due - now > 0`` agree exactly in floating point: no spinning
            due = self._last_sent + period
            now = self.clock.now()
            if now < due and not self._kick.is_set():
                try:
                    async with asyncio.timeout(due - now):
                        await self._kick.wait()
                except TimeoutError:
                    pass
                continue  # kicked, due, or moved by a synchronous send: look again
            self._kick.clear()
            self._check_silence(self.clock.now())
            try:
                await self._send_command(tr, self.commanded())
            except TransportClosed as e:
                self.counters.send_failures += 1
                self.last_error = f"send: {e or 'transport closed'}"
                self._set_state(DriverState.DISCONNECTED)  # unhealthy now, not after teardown
                raise

    async def _rx_loop(self, tr) -> None:
        while True:
            try:
                f = await tr.recv()
            except TransportClosed as e:
                if not self._stop.is_set():
                    self.last_error = f"receive: {e or 'transport closed'}"
                    self._set_state(DriverState.DISCONNECTED)
                raise
            rx = self.reassembler.feed(CanFrame(f.can_id, f.data, f.is_extended), f.timestamp)
            if rx is not None:
                self._on_transfer(rx, f.timestamp)
                # a burst (five ESC statuses at once) must not hold the loop: let a due control
                # tick run between transfers
                await asyncio.sleep(0)

    def _on_transfer(self, rx: Received, t: float) -> None:
        k = self._index_of.get(rx.source_node_id)
        if k is None:
            self.counters.foreign_transfers += 1
            return
        esc = self._escs[k]
        self._heard(esc, t)
        m = rx.message
        if isinstance(m, EscStatus):
            self.counters.status_received += 1
            if m.esc_index != esc.esc_index:
                self.counters.esc_index_mismatches += 1
                self.last_error = (f"ESC node {esc.node_id} reports esc_index {m.esc_index}, "
                                   f"configured {esc.esc_index}")
                esc.index_ok = False
            else:
                esc.index_ok = True
            sample = EscStatusSample(t=t, node_id=esc.node_id, esc_index=m.esc_index, rpm=m.rpm,
                                     voltage_v=m.voltage, current_a=m.current,
                                     temperature_k=m.temperature, error_count=m.error_count,
                                     power_rating_pct=m.power_rating_pct)
            esc.last_status = sample
            self.publish(sample)
        elif isinstance(m, NodeStatus):
            self.counters.node_status_received += 1
            sample = NodeStatusSample(t=t, node_id=esc.node_id, uptime_s=m.uptime_sec,
                                      health=health_name(m.health), mode=mode_name(m.mode),
                                      vendor_status=m.vendor_specific_status_code)
            esc.last_node_status = sample
            self.publish(sample)
        else:  # a RawCommand from an ESC's node id: someone else commands with that id
            self.counters.foreign_transfers += 1

    def _heard(self, esc: EscState, t: float) -> None:
        if esc.online is not True:
            ref = esc.last_heard if esc.last_heard is not None else self._session_t0
            esc.online = True
            self.counters.esc_online_events += 1
            self.publish(EscOnline(t=t, node_id=esc.node_id, online=True, silent_s=max(0.0, t - ref)))
        esc.last_heard = t
        self._update_state()

    def _check_silence(self, now: float) -> None:
        to = self.cfg.esc_silent_timeout
        for esc in self._escs:
            if esc.online is False:
                continue
            ref = esc.last_heard if esc.last_heard is not None else self._session_t0
            if now - ref >= to:
                esc.online = False
                esc.offline_events += 1
                self.counters.esc_offline_events += 1
                self.last_error = f"ESC node {esc.node_id} (index {esc.esc_index}) silent for {now - ref:.2f} s"
                self.publish(EscOnline(t=now, node_id=esc.node_id, online=False, silent_s=now - ref))
        self._update_state()

    def _update_state(self) -> None:
        if self.state not in (DriverState.STREAMING, DriverState.DEGRADED):
            return
        if any(e.online is False for e in self._escs):
            self._set_state(DriverState.DEGRADED)
        else:
            self._set_state(DriverState.STREAMING)

    def publish(self, measurement: Any) -> None:
        self.counters.measurements += 1
        self.last_measurement_t = self.clock.now()
        self.notify(measurement)

    async def _close_transport(self) -> None:
        tr, self.transport = self.transport, None
        if tr is not None:
            try:
                await tr.close()
            except Exception:
                pass


async def _quiet(t: asyncio.Future) -> None:
    try:
        await t
    except BaseException:
        pass


__all__ = ["ThrusterConfig", "ThrusterDriver", "ThrusterCounters", "EscState", "PortError"]
