"""From the arbiter's decision to a body wrench.

The arbiter grants each axis to one request of one kind. Pose grants become position
references (surge->north, sway->east, heave->down, yaw), velocity grants body-velocity
references (u, v, w, r), and wrench grants are added to the output as they are. The selected
controller runs the DoFs it is made for; a DoF of the other kind falls back to the cascade
(which runs either loop), so that a joystick velocity request still works under the unique
position PID, and a held pose still works under the velocity controller.
"""

from __future__ import annotations

import numpy as np

from common.tomlconf import from_dict
from onboard.gnc.arbiter import AXES, Decision, Kind
from onboard.gnc.control.controllers import ControlConfig, Reference, make_controller
from vehicle.model import VehicleModel

POSE_REF = {"surge": "north", "sway": "east", "heave": "down", "yaw": "yaw"}
VEL_REF = {"surge": "u", "sway": "v", "heave": "w", "yaw": "r"}
CONTROLLED = ("surge", "sway", "heave", "yaw")
WRENCH_INDEX = {"surge": 0, "sway": 1, "heave": 2, "roll": 3, "pitch": 4, "yaw": 5}


class RuntimeController:
    def __init__(self, name: str, model: VehicleModel, rate: float, control: dict):
        self.name = name
        cfg = from_dict(ControlConfig, {**control, "rate": rate}, "[control]")
        self.config = cfg
        self.gains = cfg.gains(model)
        self.defaults = self.gains  # the configured (derived) gains: the reference of the limits
        self.primary = make_controller(name, model, cfg, self.gains)
        self.fallback = self.primary if name == "cascade" else make_controller("cascade", model, cfg, self.gains)
        self.handles = {"velocity": {Kind.VELOCITY}, "cascade": {Kind.POSE, Kind.VELOCITY},
                        "position": {Kind.POSE}}[name]

    def compute(self, t: float, d: Decision, nav) -> tuple[np.ndarray, dict]:
        tau = np.zeros(6)
        # controller -> {axis: (reference field, value)}; the primary always ticks, so its
        # off DoFs reset and its clock stays current
        groups: dict[int, tuple[object, dict]] = {id(self.primary): (self.primary, {})}
        for g in d.grants:
            if g.kind == Kind.WRENCH:
                tau[WRENCH_INDEX[g.axis]] += g.value
            elif g.kind is not None and g.axis in CONTROLLED:
                key = POSE_REF[g.axis] if g.kind == Kind.POSE else VEL_REF[g.axis]
                ctl = self.primary if g.kind in self.handles else self.fallback
                groups.setdefault(id(ctl), (ctl, {}))[1][g.axis] = (key, g.value)
        diag: dict = {"dofs": {}}
        if not nav.valid:
            # no estimate to close a loop on: only direct wrench requests act
            diag["note"] = "navigation invalid: position/velocity loops off"
            return tau, diag
        for ctl, axes in groups.values():
            ref = Reference(**dict(axes.values()), **{f"enable_{a}": a in axes for a in CONTROLLED})
            w = ctl.update(t, ref, nav)
            tau += np.asarray(w.tau, dtype=float)
            # the DofDiag objects: turned into payloads only when control/state is built
            diag["dofs"].update({dof: dg for dof, dg in w.dofs.items() if dof in axes})
        return tau, diag

    @staticmethod
    def _check_loop(loop: str, dof: str) -> None:
        if loop not in ("velocity", "pose", "position"):
            raise ValueError(f"loop must be velocity, pose or position, not {loop!r}")
        if dof not in CONTROLLED:
            raise ValueError(f"dof must be one of {', '.join(CONTROLLED)}, not {dof!r}")

    def default_gains(self, loop: str, dof: str):
        """The configured PidGains of one loop and DoF (before any run-time change)."""
        self._check_loop(loop, dof)
        return self.defaults.loop(loop)[dof]

    def set_gains(self, loop: str, dof: str, **kw) -> dict:
        self._check_loop(loop, dof)
        for k, v in kw.items():
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"{k} must be a finite number >= 0, got {v!r}")
        self.gains = self.gains.with_overrides(loop, dof, **kw)
        for c in {id(self.primary): self.primary, id(self.fallback): self.fallback}.values():
            c.set_gains(self.gains)
        g = self.gains.loop(loop)[dof]
        return {"kp": g.kp, "ki": g.ki, "kd": g.kd, "i_limit": g.i_limit, "out_limit": g.out_limit}


def build_controller(name: str, model: VehicleModel, rate: float, control: dict) -> RuntimeController:
    return RuntimeController(name, model, rate, control)


__all__ = ["RuntimeController", "build_controller", "AXES"]
