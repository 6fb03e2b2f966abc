"""The paper's three simple controllers for surge, sway, heave and yaw (COLA2 style).

All three share one interface, ``update(t, ref, nav) -> Wrench6``:

* ``nav``: anything with attributes north, east, down, roll, pitch, yaw (NED, rad) and u, v, w,
  p, q, r (body, m/s and rad/s), e.g. :class:`onboard.gnc.navigation.ekf.NavState`;
* ``ref``: a :class:`Reference` with optional position refs (north, east, down, yaw), optional
  velocity refs (u, v, w, r) and per-axis enable flags;
* result: :class:`Wrench6`, the body wrench ``[X, Y, Z, 0, 0, N]`` (roll and pitch are passively
  stable, BG = 0.23 m, and not controlled) plus per-DoF diagnostics for logging.

Controllers
-----------
:class:`VelocityController`
    One PI per DoF on the body velocities u, v, w, r, plus the model feed-forward
    ``D(nu_d) nu_d + g(eta)`` (damping of the desired velocity, restoring forces at the measured
    attitude) so the integrator carries only model error.
:class:`CascadeController`
    Pose P(ID) -> desired velocity (clipped to ``max_velocity``) -> the velocity loop above, as
    COLA2's OnlyThrustersController. A velocity ref given together with a position ref is added
    to the pose-loop output as a velocity feed-forward (trajectory tracking).
:class:`PositionController`
    The "unique position PID": one PID per DoF from position error straight to force, the
    derivative on the measured velocity (no kick on set-point steps), plus the restoring-force
    feed-forward ``g(eta)``. Choice: the restoring force (net buoyancy B - W = 26.9 N up, rotated
    with the attitude) is a known, slowly varying bias; compensating it from the model keeps
    the integrator near zero, so its windup and its slow overshoot tail after steps stay small,
    and the vehicle does not float up while the integrator would be charging. A velocity ref
    makes the derivative act on the velocity error (``-kd (y_dot - v_ref)``).

Frames: the horizontal position error is rotated into the heading-aligned horizontal frame
``e_x = cos(psi) e_n + sin(psi) e_e``, ``e_y = -sin(psi) e_n + cos(psi) e_e``; the depth error is
plain; the yaw error is wrapped to [-pi, pi). Desired velocities and forces in that frame are
used as body-frame u, v, w / X, Y, Z; the difference is of order 1 - cos(roll/pitch), negligible
for this passively stable vehicle. Measured rates for the derivative terms are the heading-frame
horizontal velocity, the NED down rate and the Euler yaw rate, all from ``J(eta) nu``.

Per-DoF modes: a DoF is *off* (zero force, its PIDs reset) when its enable flag is false or no
usable reference is given: surge/sway position control needs both north and east.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from common.tomlconf import q
from onboard.gnc.control.pid import Pid, PidGains, wrap_angle
from onboard.gnc.control.tuning import (DOF_INDEX, DOFS, LOOPS, MAX_VELOCITY, MAX_WRENCH, ControlGains,
                                        TuningTargets, derive_gains)
from vehicle.model import VehicleModel, rotation_zyx

V4 = tuple[float, float, float, float]
_VEL_ATTR = {"surge": "u", "sway": "v", "heave": "w", "yaw": "r"}


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True, kw_only=True)
class GainOverrides:
    """Per DoF up to five numbers ``kp, ki, kd, i_limit, out_limit`` replacing the derived
    values in that order; an empty list keeps all derived values. Units as the loop's."""

    surge: tuple[float, ...] = q((), length=(0, 5), min=0.0, max=1e6, doc="kp, ki, kd, i_limit, out_limit")
    sway: tuple[float, ...] = q((), length=(0, 5), min=0.0, max=1e6, doc="kp, ki, kd, i_limit, out_limit")
    heave: tuple[float, ...] = q((), length=(0, 5), min=0.0, max=1e6, doc="kp, ki, kd, i_limit, out_limit")
    yaw: tuple[float, ...] = q((), length=(0, 5), min=0.0, max=1e6, doc="kp, ki, kd, i_limit, out_limit")


@dataclass(frozen=True, kw_only=True)
class ControlConfig:
    """Controller settings. Gains default to :func:`onboard.gnc.control.tuning.derive_gains` of the
    vehicle model at ``rate``; the ``velocity``/``pose``/``position`` tables override them."""

    rate: float = q(20.0, unit="Hz", min=1.0, max=1000.0, doc="control rate (also the tuning's delay)")
    max_velocity: V4 = q(MAX_VELOCITY, unit=("m/s", "m/s", "m/s", "rad/s"), min=0.0, max=10.0,
                         doc="surge, sway, heave, yaw limit of the velocity request")
    max_wrench: V4 = q(MAX_WRENCH, unit=("N", "N", "N", "N*m"), min=0.0, max=1e5,
                       doc="X, Y, Z, N output limit")
    feedforward_damping: bool = q(True, doc="add D(nu_d) nu_d in the velocity loop")
    feedforward_restoring: bool = q(True, doc="add g(eta) (net buoyancy, rotated) to the output")
    velocity: GainOverrides = q(GainOverrides(), doc="velocity PI (velocity + cascade inner loop)")
    pose: GainOverrides = q(GainOverrides(), doc="pose loop of the cascade (output in m/s, rad/s)")
    position: GainOverrides = q(GainOverrides(), doc="unique position PID")

    def gains(self, model: VehicleModel) -> ControlGains:
        """Derived gains (cached per vehicle and limits, in this process and on disk:
        :mod:`onboard.gnc.control.gain_cache`) with this config's overrides applied."""
        key = (model.params, float(self.rate), tuple(self.max_velocity), tuple(self.max_wrench))
        g = _GAIN_CACHE.get(key)
        if g is None:
            from onboard.gnc.control.gain_cache import cache_key, cached_gains
            g = cached_gains(cache_key(*key, TuningTargets()),
                             lambda: derive_gains(model, self.rate, max_velocity=self.max_velocity,
                                                  max_wrench=self.max_wrench), rate=self.rate)
            _GAIN_CACHE[key] = g
        for loop in LOOPS:
            ov: GainOverrides = getattr(self, loop)
            for dof in DOFS:
                vals = getattr(ov, dof)
                if vals:
                    names = ("kp", "ki", "kd", "i_limit", "out_limit")[:len(vals)]
                    g = g.with_overrides(loop, dof, **dict(zip(names, map(float, vals))))
        return g


_GAIN_CACHE: dict[Any, ControlGains] = {}


# --------------------------------------------------------------------------- reference / output


@dataclass(frozen=True)
class Reference:
    north: float | None = None   # m, NED
    east: float | None = None
    down: float | None = None
    yaw: float | None = None     # rad
    u: float | None = None       # m/s body (with a position ref: velocity feed-forward)
    v: float | None = None
    w: float | None = None
    r: float | None = None       # rad/s
    enable_surge: bool = True
    enable_sway: bool = True
    enable_heave: bool = True
    enable_yaw: bool = True

    def enabled(self, dof: str) -> bool:
        return bool(getattr(self, f"enable_{dof}"))

    def velocity(self, dof: str) -> float | None:
        return getattr(self, _VEL_ATTR[dof])

    @classmethod
    def hold(cls, nav, **kw) -> "Reference":
        """Hold the current pose of ``nav`` (keyword arguments override single fields)."""
        base = dict(north=float(nav.north), east=float(nav.east), down=float(nav.down), yaw=float(nav.yaw))
        base.update(kw)
        return cls(**base)


@dataclass(frozen=True)
class DofDiag:
    mode: str                        # "off", "velocity", "position"
    error: float = 0.0               # error of the loop producing the force (m/s or m, rad...)
    p: float = 0.0
    i: float = 0.0
    d: float = 0.0
    ff: float = 0.0                  # model feed-forward added to the force
    output: float = 0.0              # force / moment
    saturated: bool = False
    velocity_request: float | None = None   # cascade / velocity: desired velocity
    pose_error: float | None = None         # cascade: position error (heading frame, wrapped yaw)
    pose_saturated: bool | None = None      # cascade: velocity request clipped to max_velocity

    def to_json(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Wrench6:
    t: float
    tau: np.ndarray                    # [X, Y, Z, K, M, N], K = M = 0
    dofs: dict[str, DofDiag] = field(default_factory=dict)
    controller: str = ""

    def __array__(self, dtype=None, copy=None):
        return np.asarray(self.tau, dtype=dtype)

    def __getitem__(self, i):
        return self.tau[i]

    def __len__(self) -> int:
        return 6

    @property
    def X(self) -> float:
        return float(self.tau[0])

    @property
    def Y(self) -> float:
        return float(self.tau[1])

    @property
    def Z(self) -> float:
        return float(self.tau[2])

    @property
    def N(self) -> float:
        return float(self.tau[5])

    def to_json(self) -> dict[str, Any]:
        return {"type": "ControlWrench", "t": self.t, "controller": self.controller,
                "tau": [float(x) for x in self.tau], "dofs": {k: v.to_json() for k, v in self.dofs.items()}}


# --------------------------------------------------------------------------- shared machinery


@dataclass(frozen=True)
class _Kinematics:
    """Quantities of the measured state every controller needs, computed once per tick."""

    eta: np.ndarray
    nu: np.ndarray
    cpsi: float
    spsi: float
    rates: dict[str, float]   # heading-frame x/y rate, NED down rate, Euler yaw rate


def _kinematics(nav) -> _Kinematics:
    eta = np.array([nav.north, nav.east, nav.down, nav.roll, nav.pitch, nav.yaw], dtype=float)
    nu = np.array([nav.u, nav.v, nav.w, nav.p, nav.q, nav.r], dtype=float)
    phi, theta, psi = eta[3], eta[4], eta[5]
    ned = rotation_zyx(phi, theta, psi) @ nu[0:3]
    c, s = math.cos(psi), math.sin(psi)
    ct = math.cos(theta)
    psi_dot = (nu[4] * math.sin(phi) + nu[5] * math.cos(phi)) / (ct if abs(ct) > 1e-6 else 1e-6)
    rates = {"surge": c * ned[0] + s * ned[1], "sway": -s * ned[0] + c * ned[1], "heave": float(ned[2]),
             "yaw": psi_dot}
    return _Kinematics(eta=eta, nu=nu, cpsi=c, spsi=s, rates=rates)


def _position_errors(ref: Reference, k: _Kinematics) -> dict[str, float | None]:
    """Position error per DoF in the heading frame (None: no position reference)."""
    out: dict[str, float | None] = {"surge": None, "sway": None, "heave": None, "yaw": None}
    if ref.north is not None and ref.east is not None:
        en, ee = ref.north - k.eta[0], ref.east - k.eta[1]
        out["surge"] = k.cpsi * en + k.spsi * ee
        out["sway"] = -k.spsi * en + k.cpsi * ee
    if ref.down is not None:
        out["heave"] = ref.down - k.eta[2]
    if ref.yaw is not None:
        out["yaw"] = wrap_angle(ref.yaw - k.eta[5])
    return out


class _Base:
    name = ""

    def __init__(self, model: VehicleModel, config: ControlConfig | None = None,
                 gains: ControlGains | None = None):
        self.model = model
        self.config = config or ControlConfig()
        self.gains = gains if gains is not None else self.config.gains(model)
        self._t_last: float | None = None
        self._d_lin = np.diag(model.D_lin).copy()
        self._d_quad = np.asarray(model.D_quad, dtype=float).copy()
        self._setup()

    # dt from successive time stamps; the first call gives 0, which makes the PIDs start fresh
    def _dt(self, t: float) -> float:
        dt = 0.0 if self._t_last is None else float(t) - self._t_last
        self._t_last = float(t)
        return dt

    def reset(self) -> None:
        """Forget all loop state (integrators, last time stamp)."""
        self._t_last = None
        for pid in self._pids():
            pid.reset()
        loops = getattr(self, "loops", None)
        if loops is not None:
            for dof in DOFS:
                loops.off(dof)

    def _pids(self) -> list[Pid]:
        raise NotImplementedError

    def _restoring(self, k: _Kinematics) -> np.ndarray:
        if not self.config.feedforward_restoring:
            return np.zeros(6)
        return self.model.restoring(k.eta)

    def _damping_ff(self, dof: str, v_d: float) -> float:
        if not self.config.feedforward_damping:
            return 0.0
        i = DOF_INDEX[dof]
        return float(self._d_lin[i] * v_d + self._d_quad[i] * v_d * abs(v_d))

    def _setup(self) -> None:
        """The controller's own loops (called at construction, after the base's fields)."""

    def update(self, t: float, ref: Reference, nav) -> Wrench6:
        """One step: the wrench for ``ref`` given the navigation estimate ``nav``."""
        dt = self._dt(t)
        k = _kinematics(nav)
        tau = np.zeros(6)
        diags: dict[str, DofDiag] = {}
        self._dofs(ref, k, self._restoring(k), dt, tau, diags)
        return Wrench6(t=float(t), tau=tau, dofs=diags, controller=self.name)

    def _dofs(self, ref: Reference, k: "_Kinematics", g: np.ndarray, dt: float, tau: np.ndarray,
              diags: dict[str, DofDiag]) -> None:
        """Fill ``tau`` and ``diags`` DoF by DoF."""
        raise NotImplementedError


class _VelocityLoops:
    """The velocity PI per DoF with the model feed-forward (shared by two controllers)."""

    def __init__(self, owner: _Base):
        self.owner = owner
        self.pids = {dof: Pid(owner.gains.velocity[dof]) for dof in DOFS}
        self._v_prev: dict[str, float | None] = {dof: None for dof in DOFS}

    def run(self, dof: str, v_d: float, k: _Kinematics, g: np.ndarray, dt: float) -> tuple[float, DofDiag]:
        pid = self.pids[dof]
        i = DOF_INDEX[dof]
        v = float(k.nu[i])
        prev = self._v_prev[dof]
        accel = (v - prev) / dt if (prev is not None and dt > 0.0 and pid.gains.kd > 0.0) else 0.0
        self._v_prev[dof] = v
        ff = self.owner._damping_ff(dof, v_d) + float(g[i])
        out = pid.update(v_d - v, accel, dt, ff)
        return out, DofDiag(mode="velocity", error=v_d - v, p=pid.p, i=pid.i, d=pid.d, ff=ff, output=out,
                            saturated=pid.saturated, velocity_request=v_d)

    def off(self, dof: str) -> None:
        self.pids[dof].reset()
        self._v_prev[dof] = None


def _clip(x: float, lim: float) -> float:
    return max(-lim, min(lim, x))


# --------------------------------------------------------------------------- controllers


class VelocityController(_Base):
    """Velocity PI per DoF on u, v, w, r with the damping + restoring feed-forward."""

    name = "velocity"

    def _setup(self) -> None:
        self.loops = _VelocityLoops(self)

    def _pids(self) -> list[Pid]:
        return list(self.loops.pids.values())

    def set_gains(self, gains: ControlGains) -> None:
        self.gains = gains
        for dof, pid in self.loops.pids.items():
            pid.set_gains(gains.velocity[dof])

    def _dofs(self, ref, k, g, dt, tau, diags) -> None:
        for n, dof in enumerate(DOFS):
            v_ref = ref.velocity(dof)
            if not ref.enabled(dof) or v_ref is None:
                self.loops.off(dof)
                diags[dof] = DofDiag(mode="off")
                continue
            v_d = _clip(float(v_ref), self.config.max_velocity[n])
            tau[DOF_INDEX[dof]], diags[dof] = self.loops.run(dof, v_d, k, g, dt)


class CascadeController(_Base):
    """Pose P -> velocity request (clipped) -> velocity PI + model feed-forward."""

    name = "cascade"

    def _setup(self) -> None:
        self.loops = _VelocityLoops(self)
        self.pose_pids = {dof: Pid(self._pose_gains(dof)) for dof in DOFS}

    def _pose_gains(self, dof: str) -> PidGains:
        # the velocity request is limited by the config's max_velocity whatever the table says
        g = self.gains.pose[dof]
        lim = self.config.max_velocity[DOFS.index(dof)]
        return g if g.out_limit <= lim else g.replace(out_limit=lim)

    def _pids(self) -> list[Pid]:
        return list(self.loops.pids.values()) + list(self.pose_pids.values())

    def set_gains(self, gains: ControlGains) -> None:
        """Bumpless for the velocity PIs; the pose loop is P-only by default (ki = 0) and has no
        integral state to absorb a change of its kp, so its velocity request steps."""
        self.gains = gains
        for dof in DOFS:
            self.loops.pids[dof].set_gains(gains.velocity[dof])
            self.pose_pids[dof].set_gains(self._pose_gains(dof))

    def _dofs(self, ref, k, g, dt, tau, diags) -> None:
        errs = _position_errors(ref, k)
        for n, dof in enumerate(DOFS):
            v_ref = ref.velocity(dof)
            e = errs[dof]
            vmax = self.config.max_velocity[n]
            pose = self.pose_pids[dof]
            if not ref.enabled(dof) or (e is None and v_ref is None):
                self.loops.off(dof)
                pose.reset()
                diags[dof] = DofDiag(mode="off")
                continue
            if e is not None:
                # the pose loop sees feedback = measured rate (derivative on measurement)
                v_d = pose.update(e, k.rates[dof], dt, 0.0 if v_ref is None else float(v_ref))
                v_d = _clip(v_d, vmax)
                mode, pose_sat = "position", pose.saturated
            else:
                pose.reset()
                v_d = _clip(float(v_ref), vmax)
                mode, pose_sat = "velocity", None
            out, dg = self.loops.run(dof, v_d, k, g, dt)
            tau[DOF_INDEX[dof]] = out
            diags[dof] = replace(dg, mode=mode, pose_error=e, pose_saturated=pose_sat)


class PositionController(_Base):
    """One PID per DoF from position error to force + restoring-force feed-forward."""

    name = "position"

    def _setup(self) -> None:
        self.pids = {dof: Pid(self._limited(dof)) for dof in DOFS}

    def _limited(self, dof: str) -> PidGains:
        g = self.gains.position[dof]
        lim = self.config.max_wrench[DOFS.index(dof)]
        return g if g.out_limit <= lim else g.replace(out_limit=lim)

    def _pids(self) -> list[Pid]:
        return list(self.pids.values())

    def set_gains(self, gains: ControlGains) -> None:
        self.gains = gains
        for dof, pid in self.pids.items():
            pid.set_gains(self._limited(dof))

    def _dofs(self, ref, k, g, dt, tau, diags) -> None:
        errs = _position_errors(ref, k)
        for dof in DOFS:
            e = errs[dof]
            pid = self.pids[dof]
            if not ref.enabled(dof) or e is None:
                pid.reset()
                diags[dof] = DofDiag(mode="off")
                continue
            v_ref = ref.velocity(dof)
            rate = k.rates[dof] - (0.0 if v_ref is None else float(v_ref))
            ff = float(g[DOF_INDEX[dof]])
            out = pid.update(e, rate, dt, ff)
            tau[DOF_INDEX[dof]] = out
            diags[dof] = DofDiag(mode="position", error=e, p=pid.p, i=pid.i, d=pid.d, ff=ff, output=out,
                                 saturated=pid.saturated)


CONTROLLERS = {"velocity": VelocityController, "cascade": CascadeController, "position": PositionController}


def make_controller(kind: str, model: VehicleModel, config: ControlConfig | None = None,
                    gains: ControlGains | None = None) -> _Base:
    try:
        cls = CONTROLLERS[kind]
    except KeyError:
        raise ValueError(f"unknown controller {kind!r}; one of {', '.join(CONTROLLERS)}") from None
    return cls(model, config, gains)
