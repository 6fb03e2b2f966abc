"""Thruster setpoint <-> force maps.

``cola2_polynomial``: COLA2's force -> setpoint polynomials (one for f >= 0, one on |f| for
f < 0, negated), s = c0 + c1 f + ... + c5 f^5, clipped to [-1, 1]. The plant needs the inverse
(setpoint -> force); the polynomials are monotonic on [0, f_max] (checked when the config is
loaded), so it is tabulated once and interpolated. |s| below the polynomial's value at 0 N
(COLA2's dead band, about 0.047) gives no thrust.

``quadratic``: f = f_max s|s| (a fixed-pitch propeller at zero inflow), f_max per sign.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from vehicle.params import ThrusterModel

_TABLE = 4001


class ThrusterMap:
    def __init__(self, cfg: ThrusterModel):
        self.cfg = cfg
        self.f_max_pos = cfg.max_force_positive
        self.f_max_neg = cfg.max_force_negative
        if cfg.map == "cola2_polynomial":
            self._cp = np.array(cfg.positive_coefficients[::-1])
            self._cn = np.array(cfg.negative_coefficients[::-1])
            fp = np.linspace(0.0, self.f_max_pos, _TABLE)
            fn = np.linspace(0.0, self.f_max_neg, _TABLE)
            self._fp, self._sp = fp, np.polyval(self._cp, fp)
            self._fn, self._sn = fn, np.polyval(self._cn, fn)

    def force_to_setpoint(self, f: np.ndarray | float) -> np.ndarray:
        f = np.asarray(f, dtype=float)
        if self.cfg.map == "quadratic":
            f = np.clip(f, -self.f_max_neg, self.f_max_pos)
            return np.where(f >= 0, np.sqrt(np.abs(f) / self.f_max_pos), -np.sqrt(np.abs(f) / self.f_max_neg))
        # one compiled call (the allocation's vector, every control tick), any shape
        out = _polynomial_setpoints(f.ravel(), self._cp, self._cn, float(self.f_max_neg), float(self.f_max_pos))
        return out.reshape(f.shape)

    def setpoint_to_force(self, s: np.ndarray | float) -> np.ndarray:
        # np.minimum/maximum: np.clip's values (NaN too) without its wrapper (on the plant's 100 Hz path)
        s = np.minimum(np.maximum(np.asarray(s, dtype=float), -1.0), 1.0)
        if self.cfg.map == "quadratic":
            return np.where(s >= 0, self.f_max_pos * s * s, -self.f_max_neg * s * s)
        a = np.abs(s)
        fp = np.interp(a, self._sp, self._fp, left=0.0, right=self.f_max_pos)
        fn = np.interp(a, self._sn, self._fn, left=0.0, right=self.f_max_neg)
        return np.where(s > 0, fp, np.where(s < 0, -fn, 0.0))


@njit(cache=True, nogil=True)
def _polynomial_setpoints(f, cp, cn, f_max_neg, f_max_pos):
    """force_to_setpoint of a vector: clipped to [-f_max_neg, f_max_pos], Horner steps in
    np.polyval's order on |f| with the sign's polynomial, negated for f < 0, clipped to [-1, 1];
    0 and NaN give 0."""
    out = np.empty(f.size)
    for i in range(f.size):
        x = f[i]
        if not (x > 0.0 or x < 0.0):  # 0 and NaN: no thrust (np.where's fall-through)
            out[i] = 0.0
            continue
        x = min(max(x, -f_max_neg), f_max_pos)
        c = cp if x > 0.0 else cn
        a = abs(x)
        y = 0.0
        for k in range(c.size):
            y = y * a + c[k]
        if x < 0.0:
            y = -y
        out[i] = min(max(y, -1.0), 1.0)
    return out
