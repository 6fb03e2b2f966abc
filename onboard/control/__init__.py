"""Onboard motion control: PID, the three simple controllers, model-based tuning, metrics.

See :mod:`onboard.control.controllers` (VelocityController, CascadeController,
PositionController), :mod:`onboard.control.tuning` (derive_gains, format_table),
:mod:`onboard.control.pid` and :mod:`onboard.control.metrics`.
"""

from onboard.control.pid import Pid, PidGains, wrap_angle

__all__ = ["Pid", "PidGains", "wrap_angle"]
