"""AHRS drivers. ``xbus``: Xsens MT binary protocol codec (sans-IO)."""

from drivers.ahrs.xbus import (
    MID,
    DataID,
    MTData2,
    OutputConfig,
    XbusMessage,
    decode,
    extract,
    make_framer,
    parse,
)

__all__ = [
    "MID",
    "DataID",
    "MTData2",
    "OutputConfig",
    "XbusMessage",
    "decode",
    "extract",
    "make_framer",
    "parse",
]
