"""One control tick: navigation -> safety -> mission -> arbiter -> controller -> allocation -> ESCs.

At every tick (``runtime.control_rate``, absolute deadlines): the navigation estimate, the
safety rules over it and the devices' health (their reactions published, logged and applied:
an abort cancels the mission, abort-and-surface adds an upward wrench at SAFETY_HIGH), the
mission's requests, the arbiter's decision, the controller's wrench (plus direct wrench
requests), the allocation with DoF priority (re-derived without a failed ESC) and one DroneCAN
RawCommand right after. The tick's telemetry (nav, control, setpoints, arbiter) is published once
the tick has handed the loop back, so publishing never delays the command. A latched joystick
stop or a stop-thrusters reaction zeroes all five commands in that same tick; :meth:`ControlLoop.zero_now` does it at once (the stop command,
shutdown, a failed tick).

The navigation and ESC rules arm once navigation is valid and the ESCs are healthy, or after
``STARTUP_GRACE`` seconds, so that a vehicle that is still booting does not latch an abort.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Callable

import numpy as np

from drivers.base import DriverState
from messages.base import payload
from messages.control import ControlState, DofDiag, Wrench
from messages.thrusters import ThrusterSetpoints
from onboard.gnc.arbiter import Decision, Priority, Request
from onboard.gnc.safety import Reaction, SafetyInputs
from vehicle.allocation import Allocator

log = logging.getLogger(__name__)

def esc_faults(esc: dict) -> tuple[str, ...]:
    out = []
    for idx, st in esc.items():
        if not st.get("online", True):
            out.append(f"esc {idx} offline")
        elif st.get("health") not in (None, "OK", "ok"):
            out.append(f"esc {idx} {st.get('health')}")
    return tuple(out)


class ControlLoop:
    STARTUP_GRACE = 10.0  # s
    # Phase alignment with the DVL (real time, ``runtime.align_to_dvl``): the tick should come
    # ALIGN_LAG after an ensemble is ingested (more than the ensembles' arrival jitter, so that one
    # arriving late still makes that tick), within ALIGN_BAND. Acquisition: an ensemble outside
    # the band sets the phase at once, until ALIGN_LOCK ensembles in a row fall inside it (the
    # first ensembles after a start are ingested late by a cold process: locking on the first
    # alone left the phase 3 ms off, slewing back for 2 s). Locked (tracking): the phase moves by
    # at most ALIGN_SLEW per ensemble, so no period changes by more than that and one late
    # arrival moves nothing much; ALIGN_UNLOCK ensembles in a row outside the band (the DVL
    # restarted with another phase) re-open acquisition. 2 ms: on the HIL bench 1.5 ms let about
    # one ensemble in a hundred arrive after its tick (DVL -> RawCommand p99 5.5-10.3 ms, a whole
    # period added), 2 ms none in three runs (p99 4.0-4.6 ms, p50 3.4-3.7).
    ALIGN_LAG = 0.002
    ALIGN_BAND = 0.0005
    ALIGN_SLEW = 0.0003
    ALIGN_LOCK = 3
    ALIGN_UNLOCK = 5

    def __init__(self, daemon, controller, controller_name: str):
        self.d = daemon
        self.controller = controller
        self.controller_name = controller_name
        self.allocator = Allocator(daemon.model)
        self._alloc_cache: dict[tuple[int, ...], Allocator] = {}
        n = daemon.model.n_thrusters
        self.setpoints = np.zeros(n)
        self.tau = np.zeros(6)
        self.last_decision: Decision | None = None
        self.last_nav = None
        self.armed_at: float | None = None
        self.ticks = 0
        self.on_tick: list[Callable] = []
        self.ticker = None          # the daemon's control ticker, once running
        self.phase_shifts = 0
        self.phase_locked = False
        self._run = 0   # acquiring: ensembles in a row inside the band; locked: outside it

    def align(self, t_ingest: float) -> None:
        """A DVL ensemble was ingested at ``t_ingest``: move the tick phase towards ALIGN_LAG."""
        tk = self.ticker
        if tk is None:
            return
        err = (tk.next_deadline - t_ingest) % tk.period - self.ALIGN_LAG
        inside = abs(err) <= self.ALIGN_BAND
        if not inside:
            slew = self.ALIGN_SLEW if self.phase_locked else tk.period
            tk.shift(-max(-slew, min(slew, err)))
            self.phase_shifts += 1
        if not self.phase_locked:
            self._run = self._run + 1 if inside else 0
            if self._run >= self.ALIGN_LOCK:
                self.phase_locked, self._run = True, 0
        else:
            self._run = 0 if inside else self._run + 1
            if self._run >= self.ALIGN_UNLOCK:
                self.phase_locked, self._run = False, 0

    @property
    def thrusters(self):
        return self.d.devices.thrusters

    def zero_now(self) -> None:
        self.setpoints = np.zeros(self.d.model.n_thrusters)
        if self.thrusters is not None:
            self.thrusters.set_setpoints(self.setpoints)

    def tick(self, t: float) -> None:
        d = self.d
        nav = d.navigator.state(t)
        self.last_nav = nav
        esc = self.thrusters.esc_states() if self.thrusters is not None else {}
        faults = esc_faults(esc)
        level = self._safety(t, nav, faults)
        for req in d.mission.tick(t, nav, d.ttl):
            d.arbiter.submit(req)
        dec = d.arbiter.decide(t)
        self.last_decision = dec
        diag: dict = {}
        if dec.stopped or level >= Reaction.STOP_THRUSTERS:
            tau, sp = np.zeros(6), np.zeros(d.model.n_thrusters)
        else:
            tau, diag = self.controller.compute(t, dec, nav)
            failed = tuple(sorted(i for i, st in esc.items() if not st.get("online", True)))
            sp = (self.allocator if not failed else self._allocator_without(failed)).allocate(tau).setpoints
        self.tau = tau
        self.setpoints = np.asarray(sp, dtype=float)
        if self.thrusters is not None:
            self.thrusters.set_setpoints(self.setpoints)
            self.thrusters.send_now()  # one RawCommand per control tick, right after it
        self.ticks += 1
        # telemetry never delays control: it goes out once this tick has handed the loop back
        asyncio.get_running_loop().call_soon(self._publish, t, nav, dec, tau, diag, self.setpoints)
        for cb in self.on_tick:
            cb(d, t)

    def _safety(self, t: float, nav, faults: tuple[str, ...]) -> Reaction:
        d = self.d
        if self.armed_at is None and ((nav.valid and not faults) or t - d.started_at >= self.STARTUP_GRACE):
            self.armed_at = t
        armed = self.armed_at is not None
        # the serial drivers are healthy exactly when streaming; the full health record is built
        # at the health rate only
        unhealthy = tuple(n for n, drv in d.devices.drivers.items()
                          if drv is not self.thrusters and drv.state != DriverState.STREAMING)
        hb_age = None if d.heartbeat_t is None else t - d.heartbeat_t
        before = d.safety.level
        events = d.safety.evaluate(SafetyInputs(
            t=t, nav_valid=nav.valid or not armed, depth_m=nav.down if nav.initialised else None,
            esc_faults=faults if armed else (), mission_elapsed_s=d.mission.elapsed(t),
            heartbeat_age_s=hb_age, unhealthy_drivers=unhealthy if armed else ()))
        for ev in events:
            d.publisher.publish("safety/events", payload(ev))
            log.warning("safety: %s (%s): %s", ev.rule, ev.reaction, ev.detail)
            if Reaction.parse(ev.reaction) >= Reaction.ABORT_MISSION:
                d.mission.abort(f"safety: {ev.rule}")
        level = d.safety.level
        if level != before:
            log.warning("safety level %s -> %s", before.name.lower(), level.name.lower())
        if level >= Reaction.ABORT_AND_SURFACE:
            d.arbiter.submit(Request.make("safety", Priority.SAFETY_HIGH, "wrench", t, d.ttl,
                                          heave=-d.cfg.runtime.safety.surface_force_n))
        return level

    def _allocator_without(self, failed: tuple[int, ...]) -> Allocator:
        a = self._alloc_cache.get(failed)
        if a is None:
            a = self._alloc_cache[failed] = Allocator(self.d.model, disabled=failed)
        return a

    def setpoints_message(self, t: float, setpoints=None, **extra) -> dict:
        """The ``thrusters/setpoints`` payload (default: the current setpoints)."""
        sp = self.setpoints if setpoints is None else setpoints
        return payload(ThrusterSetpoints(t=t, setpoints=sp.tolist(), names=list(self.d.model.thruster_names),
                                         **extra))

    def _publish(self, t, nav, dec: Decision, tau, diag, setpoints) -> None:
        pub = self.d.publisher.publish_lazy   # built only when someone listens

        def control_state() -> dict:
            dofs = {k: DofDiag(**v.to_json()) for k, v in diag.get("dofs", {}).items()}
            rest = {k: v for k, v in diag.items() if k != "dofs"}  # "note"; anything else is a TypeError
            return payload(ControlState(t=t, controller=self.controller_name, wrench=Wrench(*tau.tolist()),
                                        dofs=dofs, **rest))
        pub("nav/state", nav.to_json)
        pub("control/state", control_state)
        pub("thrusters/setpoints", lambda: self.setpoints_message(t, setpoints))
        pub("arbiter/state", dec.to_json)
