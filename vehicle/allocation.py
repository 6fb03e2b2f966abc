"""Thrust allocation: f = T^+ tau, with saturation handled by DoF priority (COLA2 style).

The wrench is added one DoF at a time in priority order (default yaw, surge, sway, heave, roll,
pitch). Each DoF's thruster increment T^+[:, dof] tau_dof is scaled by the largest factor in [0, 1]
that keeps every thruster inside [-f_max_neg, +f_max_pos] given what the earlier DoFs used, so the
high-priority DoFs are kept exactly and the later ones shrink. Then force -> setpoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from vehicle.model import VehicleModel

DOF_INDEX = {"surge": 0, "sway": 1, "heave": 2, "roll": 3, "pitch": 4, "yaw": 5}
DEFAULT_PRIORITY = ("yaw", "surge", "sway", "heave", "roll", "pitch")


@dataclass(frozen=True)
class Allocation:
    forces: np.ndarray      # N per thruster
    setpoints: np.ndarray   # [-1, 1] per thruster
    achieved: np.ndarray    # T f, the wrench actually produced
    scale: np.ndarray       # factor applied to each DoF's request (1 = met)


class Allocator:
    """``disabled``: thrusters known dead (an ESC offline); they get zero force and the pseudo-
    inverse is taken over the others, so the DoFs they still span are kept."""

    def __init__(self, model: VehicleModel, priority: tuple[str, ...] = DEFAULT_PRIORITY,
                 disabled: tuple[int, ...] = ()):
        self.model = model
        self.T = model.T
        mask = np.ones(model.T.shape[1], dtype=bool)
        mask[list(disabled)] = False
        self.disabled = tuple(disabled)
        self.T_pinv = np.zeros((model.T.shape[1], 6))
        self.T_pinv[mask] = np.linalg.pinv(model.T[:, mask])
        self.order = [DOF_INDEX[d] for d in priority]
        if sorted(self.order) != list(range(6)):
            raise ValueError(f"priority must name each of the six DoFs once: {priority}")
        self._order = np.asarray(self.order, dtype=np.int64)
        self.f_lo = -model.f_max_neg
        self.f_hi = model.f_max_pos
        self.allocate(np.zeros(6))  # compile (or load) the kernels now, not in the first tick

    def allocate(self, tau) -> Allocation:
        f, scale = _prioritised(np.asarray(tau, dtype=float), self.T_pinv, self._order,
                                float(self.f_lo), float(self.f_hi))
        sp = self.model.thruster_map.force_to_setpoint(f)
        return Allocation(forces=f, setpoints=sp, achieved=self.T @ f, scale=scale)


@njit(cache=True, nogil=True)
def _prioritised(tau, T_pinv, order, f_lo, f_hi):
    """(forces, scale per DoF): the DoFs added in ``order``, each scaled into what the earlier
    ones left of [f_lo, f_hi] (compiled: the control tick's allocation in one call)."""
    n = T_pinv.shape[0]
    f = np.zeros(n)
    df = np.empty(n)
    scale = np.ones(6)
    for d in order:
        if tau[d] == 0.0:
            continue
        s = 1.0
        for i in range(n):
            df[i] = T_pinv[i, d] * tau[d]
            if df[i] > 1e-12:
                s = min(s, max(0.0, (f_hi - f[i]) / df[i]))
            elif df[i] < -1e-12:
                s = min(s, max(0.0, (f_lo - f[i]) / df[i]))
        for i in range(n):
            f[i] = min(max(f[i] + s * df[i], f_lo), f_hi)
        scale[d] = s
    return f, scale
