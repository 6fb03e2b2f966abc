"""Navigation filter (the COLA2 navigator, ``ekf_position_velocity``), sans-IO.

The filter consumes the drivers' measurements (:class:`~messages.sensors.AhrsSample`,
:class:`~messages.sensors.DvlSample`, :class:`~messages.sensors.DepthSample`) through
``on_ahrs`` / ``on_dvl`` / ``on_depth`` and answers ``state(t)``. It never reads a clock, a socket
or a file: every time comes from the samples, so it runs the same in a replay, a lockstep
simulation and on the vehicle.

Frames and units: world NED, body x-forward / y-starboard / z-down (Fossen), SI, radians.
``rotation_zyx(roll, pitch, yaw)`` is the body->NED rotation; a sensor mount's
``rotation_zyx(*mount.orientation)`` is the sensor->body rotation (as in the emulators,
``world.emulators.base.sensor_kinematics``).

Model
-----
State ``x = [north, east, down, u, v, w]`` (position of the body origin CO in NED, body-frame
linear velocity). Orientation and angular rate are **not** estimated: the latest AHRS sample is
taken as truth and used as an input.

* Prediction (constant velocity): ``p += R v dt``, ``v`` unchanged; ``F = [[I, R dt], [0, I]]``.
  ``R`` is the attitude at the middle of the step, extrapolated from the latest AHRS sample with
  its body rates (at most ``attitude_extrapolation_max`` seconds), which removes the half-step
  heading lag of holding the attitude. Process noise is acceleration noise mapped by
  ``G = [0.5 dt^2 R; dt I]``: ``Q_k = G diag(accel_noise) G^T / dt``. ``accel_noise`` is therefore
  a spectral density (m^2/s^3, i.e. (m/s^2)^2 per Hz), so the covariance growth does not depend
  on how many sensor events split an interval. COLA2 applies ``G diag(0.02) G^T`` once per
  prediction, and predicts on every IMU message (20 Hz on the Girona500), which is the same
  growth as a density of 0.02 x 0.05 s = 0.001 m^2/s^3: the default here. (Taking 0.02 itself
  as the density would let the velocity std grow by 0.06 m/s between 5 Hz DVL pings, and the
  16-sigma velocity gate would then pass almost any jump.)
* Depth update: the sensor reads the depth of its own point, so ``z = down + (R r_depth)_z``,
  ``H = [0 0 1 0 0 0]``.
* DVL update (bottom track; water track as an optional fallback): instrument-frame velocity
  ``v_i`` -> body axes ``R_mount v_i`` (velocity of the transducer) -> velocity of CO
  ``v = R_mount v_i - omega x r_dvl`` (omega = latest AHRS body rate), ``H = [0 I]``. Rejected
  when any |instrument component| >= ``dvl_max_speed``, when the status is invalid or the vector
  is missing / not finite.
* Outlier gates: Mahalanobis distance ``sqrt(y^T S^-1 y)`` (in sigmas, not squared) against
  ``position_gate`` (30, depth) and ``velocity_gate`` (16, DVL), as the COLA2 update call.
  After ``gate_override_after`` consecutive gate rejections of one sensor the next measurement is
  accepted anyway (counted as ``<sensor>_gate_override``) with the covariance of the measured
  states inflated to the innovation, so a real step (a re-zeroed sensor, a filter that went
  wrong) is followed instead of being rejected forever.
* Initialisation: once an AHRS sample, a depth sample and a usable DVL velocity have all arrived,
  at the time of the last of them: north = east = 0 (see :meth:`Navigator.reset_position`),
  down from the latest depth, velocity from the latest DVL, ``P = diag(initial_covariance)``.
* AHRS mount: the AHRS reports the attitude of its own frame, ``R_sensor`` (sensor->NED), and its
  rates in its own axes. With ``R_mount`` (sensor->body) the body attitude is
  ``R_body = R_sensor R_mount^T`` and the body rate ``omega = R_mount omega_sensor``. With a zero
  mount orientation the AHRS values pass through unchanged.
* Altitude: ``altitude_m`` of the DVL is taken as the range to a flat bottom along the
  instrument z axis (what the driver publishes: RDI "vertical" range); the altitude of CO is
  ``altitude * (R R_mount)[2, 2] + (R r_dvl)_z``. It is dropped (``None``) after
  ``altitude_timeout`` without a new one.

Out-of-order samples
--------------------
A sample older than the filter time is never predicted backwards. Its update is applied at the
current filter time (a lag of at most ``max_sample_lag``) and counted as ``out_of_order``; one
older than that is dropped (``too_old``). An AHRS sample older than the latest AHRS sample is
dropped (``out_of_order``), so the attitude never goes back in time. A frozen AHRS (packets keep
coming, values do not change) is caught by ``ahrs_frozen_after``: a MEMS AHRS with noise never
repeats its attitude and rates bit for bit, so from that many identical samples in a row on they
are dropped (``ahrs_frozen``) and the attitude goes stale as if the sensor were silent.

Health (``NavState.valid`` / ``reasons``)
-----------------------------------------
Not valid when not initialised, when the AHRS is older than ``ahrs_timeout`` (1 s), the last
accepted depth older than ``depth_timeout`` (2 s), or the last accepted DVL velocity older than
``max(dvl_timeout, dead_reckoning_timeout)``. Between ``dvl_timeout`` (2 s) and
``dead_reckoning_timeout`` the filter dead-reckons on its last velocity: still valid,
``dead_reckoning`` is set and a warning says since when.

``state(t)`` does **not** mutate the filter: it predicts a copy of the state to ``t`` (or returns
the current estimate when ``t`` is not later than the filter time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.tomlconf import q
from messages.base import payload
from messages.nav import NavState as NavMessage
from messages.sensors import AhrsSample, DepthSample, DvlSample
from onboard.gnc.navigation.kernels import predict, rotate_by_rate
from vehicle.model import cross3, euler_zyx, rotation_zyx
from vehicle.params import SensorMount

V3 = tuple[float, float, float]
V6 = tuple[float, float, float, float, float, float]


@dataclass(frozen=True, kw_only=True)
class NavConfig:
    ahrs_timeout: float = q(1.0, unit="s", min=0.0, max=60.0, min_open=True,
                            doc="nav invalid when the last AHRS sample is older")
    dvl_timeout: float = q(2.0, unit="s", min=0.0, max=60.0, min_open=True,
                           doc="dead reckoning starts when the last accepted DVL velocity is older")
    depth_timeout: float = q(2.0, unit="s", min=0.0, max=60.0, min_open=True,
                             doc="nav invalid when the last accepted depth is older")
    altitude_timeout: float = q(5.0, unit="s", min=0.0, max=600.0, min_open=True,
                                doc="altitude reported as None when the last one is older")
    dead_reckoning_timeout: float = q(10.0, unit="s", min=0.0, max=3600.0,
                                      doc="nav invalid when no DVL velocity for longer "
                                          "(<= dvl_timeout: invalid at dvl_timeout)")
    dvl_max_speed: float = q(1.2, unit="m/s", min=0.0, max=10.0, min_open=True,
                             doc="DVL sample rejected if any |instrument component| >= this")
    accel_noise: V3 = q((0.001, 0.001, 0.001), unit="1", min=0.0, max=100.0,
                        doc="acceleration noise spectral density per body axis, m^2/s^3 "
                            "(COLA2's 0.02 per 20 Hz prediction step = 0.001)")
    initial_covariance: V6 = q((2.0, 2.0, 0.5, 0.02, 0.02, 0.02), unit="1", min=0.0, max=1e6,
                               min_open=True, doc="initial P diagonal: m^2 (N, E, D), (m/s)^2 (u, v, w)")
    dvl_sigma: float = q(0.003, unit="m/s", min=0.0, max=1.0, min_open=True,
                         doc="bottom-track velocity std-dev per axis")
    water_track_sigma: float = q(0.05, unit="m/s", min=0.0, max=5.0, min_open=True,
                                 doc="water-track (fallback) velocity std-dev per axis")
    use_water_track: bool = q(False, doc="use water-track velocity when bottom track is invalid")
    depth_sigma: float = q(0.02, unit="m", min=0.0, max=10.0, min_open=True,
                           doc="depth measurement std-dev")
    position_gate: float = q(30.0, unit="1", min=0.0, max=1e6, min_open=True,
                             doc="Mahalanobis distance gate (sigmas) of position (depth) updates")
    velocity_gate: float = q(16.0, unit="1", min=0.0, max=1e6, min_open=True,
                             doc="Mahalanobis distance gate (sigmas) of velocity (DVL) updates")
    gate_override_after: int = q(25, min=0, max=100000,
                                 doc="accept after this many consecutive gate rejections (0 = never)")
    max_sample_lag: float = q(0.5, unit="s", min=0.0, max=60.0,
                              doc="older out-of-order samples are dropped, newer applied at filter time")
    attitude_extrapolation_max: float = q(0.2, unit="s", min=0.0, max=5.0,
                                          doc="longest extrapolation of the AHRS attitude with its rates")
    ahrs_frozen_after: int = q(10, min=0, max=100000,
                               doc="identical AHRS samples in a row treated as a frozen sensor (0 = off)")


# --------------------------------------------------------------------------- outputs


@dataclass(frozen=True, slots=True)
class NavState:
    t: float
    north: float
    east: float
    down: float
    roll: float
    pitch: float
    yaw: float
    u: float
    v: float
    w: float
    p: float
    q: float
    r: float
    altitude: float | None
    valid: bool
    initialised: bool
    dead_reckoning: bool
    reasons: tuple[str, ...]
    warnings: tuple[str, ...]
    position_std: V3
    velocity_std: V3
    ages: dict[str, float | None] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The ``nav/state`` payload (:class:`messages.nav.NavState`; non-finite values are null)."""
        return payload(NavMessage(
            t=self.t, north_m=self.north, east_m=self.east, down_m=self.down,
            roll_rad=self.roll, pitch_rad=self.pitch, yaw_rad=self.yaw,
            u_mps=self.u, v_mps=self.v, w_mps=self.w, p_radps=self.p, q_radps=self.q, r_radps=self.r,
            altitude_m=self.altitude, valid=self.valid, initialised=self.initialised,
            dead_reckoning=self.dead_reckoning, reasons=list(self.reasons), warnings=list(self.warnings),
            position_std_m=tuple(self.position_std), velocity_std_mps=tuple(self.velocity_std),
            ages_s=dict(self.ages)))


UPDATE_KEYS = ("ahrs", "dvl", "dvl_water", "depth", "altitude")
REJECTION_KEYS = ("dvl_speed", "dvl_invalid", "dvl_mahalanobis", "depth_mahalanobis",
                  "dvl_gate_override", "depth_gate_override", "nonfinite", "out_of_order", "too_old",
                  "ahrs_frozen")


@dataclass
class NavCounters:
    """``updates``: accepted samples per sensor (``dvl_water``: water-track fallback updates).
    ``rejections``: by reason; ``out_of_order`` counts samples older than the filter time (applied
    without prediction, or dropped for the AHRS); ``*_gate_override`` counts forced acceptances
    (they are also counted in ``updates``)."""
    updates: dict[str, int] = field(default_factory=lambda: dict.fromkeys(UPDATE_KEYS, 0))
    rejections: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECTION_KEYS, 0))

    def to_json(self) -> dict[str, Any]:
        return {"updates": dict(self.updates), "rejections": dict(self.rejections)}


# --------------------------------------------------------------------------- helpers


def _finite(*xs: Any) -> bool:
    try:
        return all(math.isfinite(float(x)) for x in xs)
    except (TypeError, ValueError):
        return False


@dataclass
class _Attitude:
    t: float
    R: np.ndarray          # body -> NED
    omega: np.ndarray      # body rates
    rpy: tuple[float, float, float]


# --------------------------------------------------------------------------- filter


class Navigator:
    """EKF on [north, east, down, u, v, w]; see the module docstring."""

    def __init__(self, cfg: NavConfig | None = None, dvl_mount: SensorMount | None = None,
                 depth_mount: SensorMount | None = None, ahrs_mount: SensorMount | None = None):
        self.cfg = cfg or NavConfig()
        self._accel_noise = np.asarray(self.cfg.accel_noise, dtype=float)
        # compile (or load from numba's cache) the kernels now, not in the first control tick
        predict(np.zeros(6), np.eye(6), np.eye(3), 0.01, np.ones(3))
        rotate_by_rate(np.eye(3), np.zeros(3), 0.01)
        zero = SensorMount(position=(0.0, 0.0, 0.0))
        dvl_mount, depth_mount, ahrs_mount = dvl_mount or zero, depth_mount or zero, ahrs_mount or zero
        self.r_dvl = np.asarray(dvl_mount.position, dtype=float)
        self.R_dvl = rotation_zyx(*dvl_mount.orientation)
        self.r_depth = np.asarray(depth_mount.position, dtype=float)
        self.R_ahrs = rotation_zyx(*ahrs_mount.orientation)
        self._ahrs_identity = bool(np.allclose(self.R_ahrs, np.eye(3), atol=1e-12))
        self.counters = NavCounters()

        self.x = np.zeros(6)
        self.P = np.diag(self.cfg.initial_covariance).astype(float)
        self.t: float | None = None            # filter time (set at initialisation)
        self.initialised = False
        self._pos_std: float | None = None

        self._att: _Attitude | None = None
        self._ahrs_last: tuple | None = None   # last raw values, and how often they repeated
        self._ahrs_repeats = 0
        self._depth_raw: DepthSample | None = None     # latest, for initialisation
        self._dvl_vel: tuple[float, np.ndarray] | None = None  # (t, body velocity of CO)
        self._t_depth: float | None = None     # last accepted depth
        self._t_dvl: float | None = None       # last accepted DVL velocity
        self._altitude: tuple[float, float] | None = None   # (t, altitude of CO)
        self._consecutive = {"dvl": 0, "depth": 0}

    # ---- public inputs -----------------------------------------------------------------------

    def on_ahrs(self, s: AhrsSample) -> None:
        if not _finite(s.t, s.roll_rad, s.pitch_rad, s.yaw_rad, *s.rate_radps):
            self.counters.rejections["nonfinite"] += 1
            return
        if self._att is not None and s.t < self._att.t:
            self.counters.rejections["out_of_order"] += 1
            return
        raw = (s.roll_rad, s.pitch_rad, s.yaw_rad, *s.rate_radps)
        self._ahrs_repeats = self._ahrs_repeats + 1 if raw == self._ahrs_last else 0
        self._ahrs_last = raw
        if self.cfg.ahrs_frozen_after and self._ahrs_repeats >= self.cfg.ahrs_frozen_after:
            self.counters.rejections["ahrs_frozen"] += 1
            return
        Rs = rotation_zyx(s.roll_rad, s.pitch_rad, s.yaw_rad)
        ws = np.asarray(s.rate_radps, dtype=float)
        if self._ahrs_identity:
            R, w, rpy = Rs, ws, (float(s.roll_rad), float(s.pitch_rad), float(s.yaw_rad))
        else:
            R = Rs @ self.R_ahrs.T
            w = self.R_ahrs @ ws
            rpy = euler_zyx(R)
        if self.initialised:
            if self._advance(s.t, "ahrs") is None:
                return
        self._att = _Attitude(t=float(s.t), R=R, omega=w, rpy=rpy)
        self.counters.updates["ahrs"] += 1
        self._try_initialise(s.t)

    def on_depth(self, s: DepthSample) -> None:
        if not _finite(s.t, s.depth_m):
            self.counters.rejections["nonfinite"] += 1
            return
        if not self.initialised:
            self._depth_raw = s
            self._try_initialise(s.t)
            return
        t = self._advance(s.t, "depth")
        if t is None:
            return
        R = self._attitude_at(t)
        z = float(s.depth_m) - float((R @ self.r_depth)[2])
        H = np.zeros((1, 6))
        H[0, 2] = 1.0
        if self._update(np.array([z]), H, np.array([[self.cfg.depth_sigma ** 2]]),
                        self.cfg.position_gate, "depth"):
            self._t_depth = t
            self.counters.updates["depth"] += 1

    def on_dvl(self, s: DvlSample) -> None:
        if not _finite(s.t):
            self.counters.rejections["nonfinite"] += 1
            return
        meas = self._dvl_velocity(s)
        if self.initialised:
            t = self._advance(s.t, "dvl")
            if t is None:
                return
        else:
            t = float(s.t)
        if s.altitude_m is not None and _finite(s.altitude_m) and s.altitude_m > 0 and self._att is not None:
            R = self._attitude_at(t)
            alt = float(s.altitude_m) * float((R @ self.R_dvl)[2, 2]) + float((R @ self.r_dvl)[2])
            self._altitude = (t, alt)
            self.counters.updates["altitude"] += 1
        if meas is None:
            return
        v_instr, sigma, kind = meas
        if self._att is None:
            return      # lever arm needs the body rate; initialisation needs the AHRS anyway
        v = self.R_dvl @ v_instr - cross3(self._att.omega, self.r_dvl)
        if not self.initialised:
            self._dvl_vel = (t, v)
            self._try_initialise(t)
            return
        H = np.zeros((3, 6))
        H[:, 3:6] = np.eye(3)
        if self._update(v, H, np.eye(3) * sigma ** 2, self.cfg.velocity_gate, "dvl"):
            self._t_dvl = t
            self.counters.updates[kind] += 1

    def reset_position(self, north: float, east: float, std: float | None = None) -> None:
        """Set the horizontal position (e.g. from a surface GPS fix or a known start point);
        ``std`` (m) replaces its covariance (default: keep it), cross terms are cleared."""
        self.x[0], self.x[1] = float(north), float(east)
        if not self.initialised:
            self._pos_std = std
        if std is not None:
            for i in (0, 1):
                self.P[i, :] = 0.0
                self.P[:, i] = 0.0
                self.P[i, i] = float(std) ** 2

    # ---- output ------------------------------------------------------------------------------

    def state(self, t: float) -> NavState:
        """Estimate at ``t``, predicted on a copy (the filter is not mutated)."""
        cfg = self.cfg
        att = self._att
        reasons: list[str] = []
        warnings: list[str] = []
        ages: dict[str, float | None] = {
            "ahrs": None if att is None else t - att.t,
            "dvl": None if self._t_dvl is None else t - self._t_dvl,
            "depth": None if self._t_depth is None else t - self._t_depth,
            "altitude": None if self._altitude is None else t - self._altitude[0],
        }
        dead_reckoning = False
        if not self.initialised:
            missing = [n for n, ok in (("ahrs", att is not None), ("depth", self._depth_raw is not None),
                                       ("dvl", self._dvl_vel is not None)) if not ok]
            reasons.append("not initialised" + (f" (waiting for {', '.join(missing)})" if missing else ""))
            x = np.full(6, math.nan)
            P = np.full((6, 6), math.nan)
        else:
            assert self.t is not None
            x, P = self.x, self.P   # the prediction returns new arrays: the filter is not mutated
            if t > self.t:
                x, P = self._predicted(x, P, self.t, t)
            a = ages["ahrs"]
            if a is not None and a > cfg.ahrs_timeout:
                reasons.append(f"ahrs stale ({a:.1f} s)")
            d = ages["depth"]
            if d is not None and d > cfg.depth_timeout:
                reasons.append(f"depth stale ({d:.1f} s)")
            v = ages["dvl"]
            if v is not None and v > cfg.dvl_timeout:
                if v > max(cfg.dvl_timeout, cfg.dead_reckoning_timeout):
                    reasons.append(f"no dvl for {v:.1f} s")
                else:
                    dead_reckoning = True
                    warnings.append(f"dead reckoning: no dvl for {v:.1f} s")
        altitude = None
        if self._altitude is not None and ages["altitude"] is not None and ages["altitude"] <= cfg.altitude_timeout:
            altitude = self._altitude[1]
        rpy = att.rpy if att is not None else (math.nan,) * 3
        om = att.omega.tolist() if att is not None else [math.nan] * 3
        # Python floats from here (tolist): cheaper than numpy scalars for what follows
        sd = [math.sqrt(max(v, 0.0)) for v in P.diagonal().tolist()] if self.initialised else [math.nan] * 6
        xs = x.tolist()
        return NavState(
            t=float(t), north=xs[0], east=xs[1], down=xs[2],
            roll=rpy[0], pitch=rpy[1], yaw=rpy[2],
            u=xs[3], v=xs[4], w=xs[5],
            p=om[0], q=om[1], r=om[2],
            altitude=altitude, valid=not reasons, initialised=self.initialised,
            dead_reckoning=dead_reckoning, reasons=tuple(reasons), warnings=tuple(warnings),
            position_std=(sd[0], sd[1], sd[2]), velocity_std=(sd[3], sd[4], sd[5]),
            ages=ages)

    # ---- internals ---------------------------------------------------------------------------

    def _dvl_velocity(self, s: DvlSample) -> tuple[np.ndarray, float, str] | None:
        """Usable instrument-frame velocity, its sigma and the update kind; counts rejections."""
        cfg = self.cfg
        v, sigma, kind = None, cfg.dvl_sigma, "dvl"
        if s.bottom_valid and s.bottom_velocity_mps is not None and _finite(*s.bottom_velocity_mps):
            v = s.bottom_velocity_mps
        elif (cfg.use_water_track and s.water_valid and s.water_velocity_mps is not None
              and _finite(*s.water_velocity_mps)):
            v, sigma, kind = s.water_velocity_mps, cfg.water_track_sigma, "dvl_water"
        if v is None:
            self.counters.rejections["dvl_invalid"] += 1
            return None
        if any(abs(c) >= cfg.dvl_max_speed for c in v):
            self.counters.rejections["dvl_speed"] += 1
            return None
        return np.asarray(v, dtype=float), sigma, kind

    def _try_initialise(self, t: float) -> None:
        if self.initialised or self._att is None or self._depth_raw is None or self._dvl_vel is None:
            return
        t = max(float(t), self._att.t, float(self._depth_raw.t), self._dvl_vel[0])
        R = self._attitude_at(t)
        ne = self.x[0:2].copy()  # a start position given before initialisation is kept
        self.x[:] = 0.0
        self.x[0:2] = ne
        self.x[2] = float(self._depth_raw.depth_m) - float((R @ self.r_depth)[2])
        self.x[3:6] = self._dvl_vel[1]
        P0 = np.diag(self.cfg.initial_covariance).astype(float)
        if self._pos_std is not None:
            P0[0, 0] = P0[1, 1] = self._pos_std ** 2
        self.P = P0
        self.t = t
        self._t_depth = float(self._depth_raw.t)
        self._t_dvl = self._dvl_vel[0]
        self.initialised = True
        self.counters.updates["depth"] += 1
        self.counters.updates["dvl"] += 1

    def _advance(self, ts: float, sensor: str) -> float | None:
        """Predict the filter to ``ts``; return the time at which to apply the update, or None
        to drop the sample (too old)."""
        assert self.t is not None
        ts = float(ts)
        if ts >= self.t:
            if ts > self.t:
                self.x, self.P = self._predicted(self.x, self.P, self.t, ts)
                self.t = ts
            return ts
        if self.t - ts > self.cfg.max_sample_lag:
            self.counters.rejections["too_old"] += 1
            return None
        self.counters.rejections["out_of_order"] += 1
        return self.t

    def _attitude_at(self, t: float) -> np.ndarray:
        att = self._att
        if att is None:
            return np.eye(3)
        lim = self.cfg.attitude_extrapolation_max
        dt = min(max(t - att.t, -lim), lim)
        if dt == 0.0 or not att.omega.any():
            return att.R
        return rotate_by_rate(att.R, att.omega, dt)

    def _predicted(self, x: np.ndarray, P: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
        R = self._attitude_at(0.5 * (t0 + t1))
        return predict(x, P, R, t1 - t0, self._accel_noise)

    @property
    def rejection_streak(self) -> dict[str, int]:
        """Consecutive gate rejections per sensor (0 once a sample passes the gate)."""
        return dict(self._consecutive)

    def _update(self, z: np.ndarray, H: np.ndarray, Rm: np.ndarray, gate: float, sensor: str) -> bool:
        y = z - H @ self.x
        S = H @ self.P @ H.T + Rm
        d = math.sqrt(max(0.0, float(y @ np.linalg.solve(S, y))))
        if d >= gate:
            self._consecutive[sensor] += 1
            n = self.cfg.gate_override_after
            if n == 0 or self._consecutive[sensor] <= n:
                self.counters.rejections[f"{sensor}_mahalanobis"] += 1
                return False
            # forced acceptance: inflate the measured states' covariance to the innovation
            self.counters.rejections[f"{sensor}_gate_override"] += 1
            idx = [int(np.argmax(row)) for row in np.abs(H)]
            for i, yi in zip(idx, y):
                self.P[i, i] = max(self.P[i, i], float(yi) ** 2)
            S = H @ self.P @ H.T + Rm
        else:
            self._consecutive[sensor] = 0
        K = np.linalg.solve(S, H @ self.P).T          # P H^T S^-1 (S, P symmetric)
        self.x = self.x + K @ y
        IKH = np.eye(6) - K @ H
        self.P = IKH @ self.P @ IKH.T + K @ Rm @ K.T   # Joseph form
        self.P = 0.5 * (self.P + self.P.T)
        return True
