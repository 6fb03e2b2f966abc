"""Depth / pressure sensors: sans-IO codec for the Keller Series 30 bus (``keller``).
See protocols.md §5.2."""

from drivers.depth import keller

__all__ = ["keller"]
