"""Teledyne RDI Explorer DVL: sans-IO codecs for PD6 ASCII (``pd6``), PD0 binary (``pd0``) and the
command interface (``commands``). See protocols.md §3."""

from drivers.dvl import commands, pd0, pd6

__all__ = ["commands", "pd0", "pd6"]
