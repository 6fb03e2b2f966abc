"""Excitation scenario for system identification, on the emulated vehicle through the runtime.

The daemon runs in lockstep with every device emulated (drivers, navigation, control, CAN), as
in Control Scenario I; only the mission differs. :class:`ExcitationMission` excites one DoF at a
time with an open-loop body-wrench sequence while the other controlled DoFs hold the start pose:

* the excited axis gets a ``wrench`` request at ``MANUAL_TEST`` priority (source
  ``"excitation"``), the same kind of request the manual test source (``cmd/setpoint``) makes;
* the other axes of surge / sway / heave / yaw get one ``pose`` request at ``NORMAL`` priority
  (source ``"mission"``) holding the pose captured when navigation first became valid;
* between DoFs, and before the first, all four axes hold the pose for ``rest`` seconds, so the
  vehicle returns to the hold point and each segment starts near rest.

Per DoF the default sequence is a train of *doublets* (``+a`` for ``T``, ``-a`` for ``2T``, ``+a``
for ``T``) at several amplitudes ``a`` (fractions of the controller's wrench limit): the net
impulse of a doublet is zero, so the vehicle comes back near where it started (the tank is
16 x 8 x 5 m), and the sequence covers high accelerations (thrust reversals), low and high
speeds (linear vs quadratic damping). A chirp sequence is available too. The heave sequence is
applied around the nominal model's net-buoyancy bias (``B - W`` of the controller's model), so the
vehicle neither surfaces nor sinks on average.

By default the emulated vehicle starts at the centre of the tank at mid depth (an
``env_override`` of the start pose), out of the surface zone where buoyancy fades.

``run_excitation(config, out, vehicle_override=field)`` records everything to MCAP; the mission
state (``mission/state``) names the active segment. :mod:`shore.identify` reads the recording.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from onboard.arbiter import Priority, Request
from onboard.mission import Mission

AXES4 = ("surge", "sway", "heave", "yaw")
_AXIS_INDEX = {"surge": 0, "sway": 1, "heave": 2, "yaw": 5}
# fraction of the controller's wrench limit per doublet, and the doublet half-period T (s)
DEFAULT_LEVELS = {"surge": (0.25, 0.55, 0.9), "sway": (0.3, 0.6, 0.95), "heave": (0.2, 0.45, 0.75),
                  "yaw": (0.3, 0.6, 0.95)}
NAV_ACCEL_NOISE = 0.02
DEFAULT_DWELL = {"surge": 2.0, "sway": 2.0, "heave": 1.6, "yaw": 2.0}


@dataclass(frozen=True)
class Segment:
    """One DoF's excitation: ``wrench(t)`` for ``0 <= t < duration`` (t from the segment start)."""

    axis: str
    kind: str                          # "doublets" | "chirp"
    amplitudes: tuple[float, ...]      # N or N*m (doublets: one per doublet; chirp: one value)
    dwell: float = 2.0                 # doublets: half-period T (s)
    ramp: float = 0.8                  # doublets: linear transition between levels (s)
    bias: float = 0.0                  # added to the whole segment (heave: net buoyancy)
    f0: float = 0.05                   # chirp: start / end frequency (Hz) and length (s)
    f1: float = 0.6
    length: float = 20.0

    def __post_init__(self) -> None:
        if self.axis not in AXES4:
            raise ValueError(f"axis must be one of {AXES4}, not {self.axis!r}")
        if self.kind not in ("doublets", "chirp"):
            raise ValueError("kind must be doublets or chirp")
        if not self.amplitudes:
            raise ValueError("a segment needs at least one amplitude")

    @property
    def duration(self) -> float:
        return 4.0 * self.dwell * len(self.amplitudes) if self.kind == "doublets" else self.length

    def wrench(self, t: float) -> float:
        if t < 0 or t >= self.duration:
            return self.bias
        if self.kind == "doublets":
            k = int(t // (4.0 * self.dwell))
            tl = t - 4.0 * self.dwell * k                   # 0 .. 4T within doublet k
            T, r = self.dwell, min(self.ramp, 0.5 * self.dwell)
            # +a on [0, T), -a on [T, 3T), +a on [3T, 4T); linear ramps of length r centred on
            # the reversals at T and 3T, and from / to zero at the doublet's ends
            def tri(x: float) -> float:   # 0 -> 1 over [0, r]
                return min(1.0, max(0.0, x / r)) if r > 0 else float(x >= 0)
            shape = (tri(tl) - 2.0 * tri(tl - T + 0.5 * r) + 2.0 * tri(tl - 3 * T + 0.5 * r) - tri(tl - 4 * T + r))
            return self.bias + shape * self.amplitudes[k]
        # linear chirp with a raised-cosine taper (no impulse at the ends)
        T = self.length
        ph = 2 * math.pi * (self.f0 * t + 0.5 * (self.f1 - self.f0) * t * t / T)
        taper = min(1.0, t / 2.0, (T - t) / 2.0)
        return self.bias + self.amplitudes[0] * taper * math.sin(ph)


def default_plan(model, dofs=AXES4, *, max_wrench=None, levels=None, dwell=None) -> tuple[Segment, ...]:
    """Doublet trains per DoF scaled to the controller's wrench limits (``max_wrench``:
    X, Y, Z, N; default :data:`onboard.control.tuning.MAX_WRENCH`). ``model``: the controller's
    :class:`vehicle.model.VehicleModel` (its net buoyancy biases the heave segment)."""
    from onboard.control.tuning import MAX_WRENCH

    mw = dict(zip(AXES4, max_wrench or MAX_WRENCH))
    levels = {**DEFAULT_LEVELS, **(levels or {})}
    dwell = {**DEFAULT_DWELL, **(dwell or {})}
    out = []
    for dof in dofs:
        bias = 0.0
        if dof == "heave":
            bias = float(model.B - model.W)  # Z (down) that cancels the nominal net buoyancy
        lim = mw[dof] - abs(bias)
        out.append(Segment(dof, "doublets", tuple(float(a) * lim for a in levels[dof]), dwell=float(dwell[dof]),
                           bias=bias))
    return tuple(out)


@dataclass
class ExcitationMission(Mission):
    """Rest (hold pose), then each segment in turn with a rest after it; finished at the end."""

    segments: tuple[Segment, ...] = ()
    rest: float = 6.0
    name: str = "excitation"
    hold_pose: tuple[float, float, float, float] | None = None
    schedule: list[tuple[float, float, Segment | None]] = field(default_factory=list)  # (t0, t1, seg), mission time
    log: list[tuple[float, str | None, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        Mission.__init__(self)
        t = self.rest
        for seg in self.segments:
            self.schedule.append((t, t + seg.duration, seg))
            t += seg.duration + self.rest
        self.total = t

    def current(self, t: float) -> tuple[Segment | None, float]:
        """(active segment or None, time since its start) at absolute time t."""
        if self.started_at is None:
            return None, 0.0
        tm = t - self.started_at
        for t0, t1, seg in self.schedule:
            if t0 <= tm < t1:
                return seg, tm - t0
        return None, 0.0

    def tick(self, t: float, nav, ttl: float) -> list[Request]:
        if not self.active:
            return []
        if self.started_at is not None and t - self.started_at >= self.total:
            self.finished = True
            return []
        seg, ts = self.current(t)
        reqs: list[Request] = []
        if nav.valid:
            if self.hold_pose is None:
                self.hold_pose = (float(nav.north), float(nav.east), float(nav.down), float(nav.yaw))
            n, e, d, y = self.hold_pose
            vals: dict[str, float | None] = {"surge": n, "sway": e, "heave": d, "yaw": y}
            if seg is not None:
                vals[seg.axis] = None
            reqs.append(Request.make("mission", Priority.NORMAL, "pose", t, ttl, **vals))
        if seg is not None:
            w = seg.wrench(ts)
            reqs.append(Request.make("excitation", Priority.MANUAL_TEST, "wrench", t, ttl, **{seg.axis: w}))
            self.log.append((t, seg.axis, w))
        else:
            self.log.append((t, None, 0.0))
        return reqs

    def state(self) -> dict[str, Any]:
        s = super().state()
        t, axis, w = self.log[-1] if self.log else (None, None, 0.0)
        s.update({"segment": axis, "wrench": w, "hold_pose": list(self.hold_pose) if self.hold_pose else None,
                  "schedule": [{"axis": seg.axis, "t0": t0, "t1": t1} for t0, t1, seg in self.schedule]})
        return s


def ensure_recorder_encodes_numpy() -> bool:
    """Guard against a runtime without the numpy-aware recorder encoder (controller diagnostics
    carry numpy floats; an encoder without an ``enc_hook`` fails every control tick while
    recording). Returns True if it had to patch ``common.mcaplog``."""
    import msgspec

    import common.mcaplog as ml

    try:
        ml._enc.encode({"x": np.float64(1.0), "a": np.zeros(1)})
        return False
    except (TypeError, msgspec.EncodeError):
        def hook(o):
            if isinstance(o, np.generic):
                return o.item()
            if isinstance(o, np.ndarray):
                return o.tolist()
            raise TypeError(f"cannot encode {type(o).__name__}")
        ml._enc = msgspec.json.Encoder(enc_hook=hook)
        return True


def centred_environment(env, depth: float | None = None):
    """The environment with the start pose at the centre of the tank's bounding box, at
    ``depth`` (default: half the water depth)."""
    walls = np.array(env.tank.walls, dtype=float)
    n = 0.5 * (walls[:, 0].min() + walls[:, 0].max())
    e = 0.5 * (walls[:, 1].min() + walls[:, 1].max())
    d = 0.5 * env.tank.depth if depth is None else depth
    return replace(env, start=replace(env.start, north=float(n), east=float(e), down=float(d)))


def run_excitation(config: str | Path, out: str | Path, *, dofs=AXES4, vehicle_override=None,
                   segments: tuple[Segment, ...] | None = None, rest: float = 4.0, controller: str = "cascade",
                   centre: bool = True, seed: int | None = None, lockstep: bool = True, cfg=None,
                   nav_accel_noise: float | None = NAV_ACCEL_NOISE) -> dict[str, Any]:
    """Run the excitation on the emulated vehicle (plant = ``vehicle_override`` or the config's
    vehicle; the controller holding the other DoFs always uses the config's model) and record
    to ``out``. Returns the schedule and a summary.

    ``nav_accel_noise``: the EKF's acceleration-noise density for this run (None: the config's).
    The default filter (0.001 m^2/s^3, a constant-velocity model tuned for station keeping)
    gates out DVL pings whose velocity changed by more than ~0.2 m/s in 0.2 s, i.e. any
    acceleration above ~1 m/s^2; a thrust reversal of the excitation exceeds that, the filter
    then dead-reckons on a stale velocity and the pose hold drives the vehicle off. An
    identification run therefore loosens it (as an operator would), default 0.02."""
    from common.clock import run
    from onboard.config import load_config
    from onboard.daemon import Daemon
    from vehicle.model import VehicleModel

    ensure_recorder_encodes_numpy()
    cfg = cfg or load_config(config)
    if nav_accel_noise is not None:
        rt = cfg.runtime
        nav = replace(rt.navigation, accel_noise=(float(nav_accel_noise),) * 3)
        cfg = replace(cfg, runtime=replace(rt, navigation=nav))
    model = VehicleModel(cfg.vehicle)
    segs = tuple(segments) if segments is not None else default_plan(model, dofs)
    mission = ExcitationMission(segments=segs, rest=rest)
    env = centred_environment(cfg.environment) if centre else None

    async def main(clock):
        d = Daemon(cfg, clock, emulated=True, record=out, zenoh=False, controller=controller, mission=mission,
                   seed=seed, env_override=env, vehicle_override=vehicle_override)
        summary = await d.run(duration=mission.total + 0.5)
        return d, summary

    d, summary = run(main, lockstep=lockstep)
    return {"scenario": "excitation", "out": str(out), "duration_s": mission.total,
            "started_at": mission.started_at, "hold_pose": mission.hold_pose,
            "schedule": [{"axis": s.axis, "t0": (mission.started_at or 0.0) + t0, "t1": (mission.started_at or 0.0) + t1,
                          "amplitudes": list(s.amplitudes), "bias": s.bias} for t0, t1, s in mission.schedule],
            "safety": summary["safety"]["level"], "final": summary.get("truth"), "ticks": summary["ticks"]}


__all__ = ["Segment", "ExcitationMission", "default_plan", "run_excitation", "centred_environment",
           "ensure_recorder_encodes_numpy"]
