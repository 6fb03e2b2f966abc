"""Keller Series 30 pressure transmitter, "Keller bus" on half-duplex RS-485 (protocols.md §5.2).

Every frame is ``[addr][function][data...][CRC]``; the CRC is CRC-16/MODBUS (reflected poly
0xA001, init 0xFFFF, no final XOR) over all bytes before it, sent **high byte first** for the
Keller functions (> 16) and low byte first for standard Modbus functions (<= 16; an exception
reply follows the function it answers). Addresses 1..250; 250 is the transparent address every
device answers. Check values: F48 to 250 = ``FA 30 04 43``, F73 ch 1 to 250 = ``FA 49 01 A1 A7``.

======================  =============================================  =====
frame                   bytes                                          size
======================  =============================================  =====
F48 request             addr 48 CRC_H CRC_L                            4
F48 reply               addr 48 class group year week buffer state     10
                        CRC_H CRC_L
F73 request             addr 73 channel CRC_H CRC_L                    5
F73 reply               addr 73 B3 B2 B1 B0 STAT CRC_H CRC_L           9
                        (value = IEEE-754 float32 big-endian)
exception reply         addr (function | 0x80) code CRC                5
======================  =============================================  =====

Exception codes: 1 function not implemented, 2 illegal data address, 3 illegal data value,
4 slave failure, 32 device not initialised (send F48 first). F73 channels: 0 CH0, 1 P1, 2 P2,
3 T, 4 TOB1, 5 TOB2. The STAT byte's meaning is unconfirmed and kept raw.

A reply carries no length: its size follows from the function byte, so the host side framer
(``extract_reply``) and the device side framer (``extract_request``) differ. Any other function
byte is garbage (skip 1); a CRC mismatch is ``bad_checksum`` (skip 1). On the device side, a
request for another function is returned as ``UnknownRequest`` so an emulator can answer
exception 1: F30/F32/F66 (5 bytes) and F69 (4 bytes) by their documented size, any other function
when a CRC over 4 bytes (no data) or, failing that, 5 bytes (one data byte) matches. That last
guess is ambiguous for about 1 in 65536 one-data-byte requests, whose first 4 bytes happen to carry
a valid CRC; they are read as a 4-byte request. A cut frame waits for the size its function
implies, so the driver should ``reset()`` the framer on a reply timeout. Echoed
requests on adapters that echo are not recognised by ``extract_reply`` (they resynchronise away).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Union

from drivers.framing import DecodeError, Framer, Packet, Skip

__all__ = [
    "F_INIT",
    "F_READ_CHANNEL",
    "TRANSPARENT_ADDRESS",
    "Channel",
    "ExceptionCode",
    "InitRequest",
    "ReadChannelRequest",
    "UnknownRequest",
    "InitReply",
    "ChannelReply",
    "ExceptionReply",
    "Request",
    "Reply",
    "crc16_modbus",
    "decode",
    "decode_reply",
    "decode_request",
    "extract_reply",
    "extract_request",
    "make_reply_framer",
    "make_request_framer",
    "pressure_to_depth",
    "depth_to_pressure",
]

F_INIT = 48
F_READ_CHANNEL = 73
TRANSPARENT_ADDRESS = 250
_INIT_REQ, _INIT_REP, _CH_REQ, _CH_REP, _EXC = 4, 10, 5, 9, 5
# Request sizes of the other documented Keller functions (not decoded here, but their size is
# known): F30 read coefficient, F32 read configuration, F66 set address, F69 read serial number.
UNKNOWN_REQUEST_SIZES = {30: 5, 32: 5, 66: 5, 69: 4}


class Channel(IntEnum):
    CH0 = 0
    P1 = 1
    P2 = 2
    T = 3
    TOB1 = 4
    TOB2 = 5


class ExceptionCode(IntEnum):
    NOT_IMPLEMENTED = 1
    ILLEGAL_DATA_ADDRESS = 2
    ILLEGAL_DATA_VALUE = 3
    SLAVE_FAILURE = 4
    NOT_INITIALISED = 32


def _table() -> tuple[int, ...]:
    out = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0xA001 if c & 1 else c >> 1
        out.append(c)
    return tuple(out)


_CRC_TABLE = _table()


def crc16_modbus(data: bytes | bytearray | memoryview) -> int:
    """CRC-16/MODBUS of ``data`` as an int (0..65535)."""
    crc = 0xFFFF
    tab = _CRC_TABLE
    for b in data:
        crc = (crc >> 8) ^ tab[(crc ^ b) & 0xFF]
    return crc


def _crc_bytes(function: int, body: bytes) -> bytes:
    crc = crc16_modbus(body)
    return crc.to_bytes(2, "big" if (function & 0x7F) > 16 else "little")


def _frame(addr: int, function: int, data: bytes = b"") -> bytes:
    body = bytes((addr, function)) + data
    return body + _crc_bytes(function, body)


def _crc_ok(buf, start: int, size: int) -> bool:
    body = bytes(buf[start : start + size - 2])
    return bytes(buf[start + size - 2 : start + size]) == _crc_bytes(buf[start + 1], body)


def _check_addr(addr: int) -> None:
    if not 1 <= addr <= 250:
        raise ValueError(f"address {addr} outside 1..250")


def _check_u8(**values: int) -> None:
    for name, v in values.items():
        if not 0 <= v <= 255:
            raise ValueError(f"{name}={v} is not a byte")


# --- requests (host -> device) -------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class InitRequest:
    """F48: initialise and release (must precede other functions)."""

    addr: int = TRANSPARENT_ADDRESS

    def __post_init__(self) -> None:
        _check_addr(self.addr)

    def encode(self) -> bytes:
        return _frame(self.addr, F_INIT)


@dataclass(frozen=True, slots=True)
class ReadChannelRequest:
    """F73: read one channel as a float (see ``Channel``)."""

    addr: int = TRANSPARENT_ADDRESS
    channel: int = Channel.P1

    def __post_init__(self) -> None:
        _check_addr(self.addr)
        _check_u8(channel=self.channel)

    def encode(self) -> bytes:
        return _frame(self.addr, F_READ_CHANNEL, bytes((self.channel,)))


@dataclass(frozen=True, slots=True)
class UnknownRequest:
    """A CRC-valid request for a function this codec does not implement (0 or 1 data byte)."""

    addr: int
    function: int
    data: bytes = b""

    def __post_init__(self) -> None:
        _check_addr(self.addr)
        if not 0 <= self.function < 0x80 or self.function in (F_INIT, F_READ_CHANNEL):
            raise ValueError(f"function {self.function} is not an unknown request function")
        if len(self.data) > 1:
            raise ValueError("UnknownRequest carries at most one data byte")
        size = UNKNOWN_REQUEST_SIZES.get(self.function)
        if size is not None and len(self.data) != size - 4:
            raise ValueError(f"F{self.function} requests carry {size - 4} data bytes")

    def encode(self) -> bytes:
        return _frame(self.addr, self.function, bytes(self.data))


Request = Union[InitRequest, ReadChannelRequest, UnknownRequest]


# --- replies (device -> host) --------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class InitReply:
    """F48 reply: device identification and state."""

    addr: int
    device_class: int
    group: int
    year: int
    week: int
    buffer: int
    state: int

    def __post_init__(self) -> None:
        _check_addr(self.addr)
        _check_u8(device_class=self.device_class, group=self.group, year=self.year,
                  week=self.week, buffer=self.buffer, state=self.state)

    def encode(self) -> bytes:
        return _frame(self.addr, F_INIT, bytes((self.device_class, self.group, self.year,
                                                 self.week, self.buffer, self.state)))


@dataclass(frozen=True, slots=True)
class ChannelReply:
    """F73 reply: channel value (float32, in the transmitter's configured unit) and STAT byte."""

    addr: int
    value: float
    status: int = 0

    def __post_init__(self) -> None:
        _check_addr(self.addr)
        _check_u8(status=self.status)

    def encode(self) -> bytes:
        return _frame(self.addr, F_READ_CHANNEL, struct.pack(">fB", self.value, self.status))


@dataclass(frozen=True, slots=True)
class ExceptionReply:
    """Error reply; ``function`` is the request's function (sent as function | 0x80)."""

    addr: int
    function: int
    code: int  # see ExceptionCode

    def __post_init__(self) -> None:
        _check_addr(self.addr)
        if not 0 <= self.function < 0x80:
            raise ValueError(f"function {self.function} outside 0..127")
        _check_u8(code=self.code)

    def encode(self) -> bytes:
        return _frame(self.addr, self.function | 0x80, bytes((self.code,)))


Reply = Union[InitReply, ChannelReply, ExceptionReply]


# --- decoding ------------------------------------------------------------------------------------


def _reply_size(function: int) -> int | None:
    if function == F_INIT:
        return _INIT_REP
    if function == F_READ_CHANNEL:
        return _CH_REP
    if function & 0x80:
        return _EXC
    return None


def _decode_reply_at(buf, start: int, size: int) -> Reply:
    addr, func = buf[start], buf[start + 1]
    if func == F_INIT:
        return InitReply(addr, *buf[start + 2 : start + 8])
    if func == F_READ_CHANNEL:
        value, stat = struct.unpack_from(">fB", buf, start + 2)
        return ChannelReply(addr, value, stat)
    return ExceptionReply(addr, func & 0x7F, buf[start + 2])


def _check_frame(data: bytes, size: int | None, what: str) -> None:
    if size is None:
        raise DecodeError(f"function {data[1]} is not a known {what}")
    if len(data) != size:
        raise DecodeError(f"{what} for function {data[1]} is {size} bytes, got {len(data)}")
    if not 1 <= data[0] <= 250:
        raise DecodeError(f"address {data[0]} outside 1..250")
    if not _crc_ok(data, 0, size):
        raise DecodeError("CRC mismatch")


def decode_reply(data: bytes) -> Reply:
    """Decode one whole reply frame (CRC included)."""
    data = bytes(data)
    if len(data) < 2:
        raise DecodeError("Keller frame shorter than 2 bytes")
    _check_frame(data, _reply_size(data[1]), "reply")
    return _decode_reply_at(data, 0, len(data))


def decode_request(data: bytes) -> Request:
    """Decode one whole request frame (CRC included)."""
    data = bytes(data)
    if len(data) < 2:
        raise DecodeError("Keller frame shorter than 2 bytes")
    func = data[1]
    if func == F_INIT:
        size: int | None = _INIT_REQ
    elif func == F_READ_CHANNEL:
        size = _CH_REQ
    elif func in UNKNOWN_REQUEST_SIZES:
        size = UNKNOWN_REQUEST_SIZES[func]
    elif func < 0x80 and len(data) in (4, 5):
        size = len(data)
    else:
        size = None
    _check_frame(data, size, "request")
    if func == F_INIT:
        return InitRequest(data[0])
    if func == F_READ_CHANNEL:
        return ReadChannelRequest(data[0], data[2])
    return UnknownRequest(data[0], func, data[2:-2])


def decode(data: bytes) -> Request | Reply:
    """Decode a request or a reply; the two never share a (function, length) pair."""
    data = bytes(data)
    if len(data) >= 2 and _reply_size(data[1]) == len(data):
        return decode_reply(data)
    return decode_request(data)


# --- framing -------------------------------------------------------------------------------------


def extract_reply(buf: bytearray, start: int) -> Packet[Reply] | Skip | None:
    """Host side: one reply, sized by its function byte."""
    if not 1 <= buf[start] <= 250:
        return Skip(1, "garbage")
    if len(buf) - start < 2:
        return None
    size = _reply_size(buf[start + 1])
    if size is None:
        return Skip(1, "garbage")
    if len(buf) - start < size:
        return None
    if not _crc_ok(buf, start, size):
        return Skip(1, "bad_checksum")
    return Packet(size, _decode_reply_at(buf, start, size))


def extract_request(buf: bytearray, start: int) -> Packet[Request] | Skip | None:
    """Device side: one request; unknown functions become ``UnknownRequest`` (4 or 5 bytes)."""
    addr = buf[start]
    if not 1 <= addr <= 250:
        return Skip(1, "garbage")
    n = len(buf) - start
    if n < 2:
        return None
    func = buf[start + 1]
    if func & 0x80:
        return Skip(1, "garbage")
    if func in (F_INIT, F_READ_CHANNEL):
        size = _INIT_REQ if func == F_INIT else _CH_REQ
        if n < size:
            return None
        if not _crc_ok(buf, start, size):
            return Skip(1, "bad_checksum")
        if func == F_INIT:
            return Packet(size, InitRequest(addr))
        return Packet(size, ReadChannelRequest(addr, buf[start + 2]))
    known = UNKNOWN_REQUEST_SIZES.get(func)
    if known is not None:
        if n < known:
            return None
        if not _crc_ok(buf, start, known):
            return Skip(1, "bad_checksum")
        return Packet(known, UnknownRequest(addr, func, bytes(buf[start + 2 : start + known - 2])))
    if n < 4:
        return None
    if _crc_ok(buf, start, 4):
        return Packet(4, UnknownRequest(addr, func))
    if n < 5:
        return None
    if _crc_ok(buf, start, 5):
        return Packet(5, UnknownRequest(addr, func, bytes(buf[start + 2 : start + 3])))
    return Skip(1, "garbage")


def make_reply_framer(max_buffer: int = 4096) -> Framer[Reply]:
    return Framer(extract_reply, max_buffer=max_buffer)


def make_request_framer(max_buffer: int = 4096) -> Framer[Request]:
    return Framer(extract_request, max_buffer=max_buffer)


# --- conversions ---------------------------------------------------------------------------------


def pressure_to_depth(p_bar_abs: float, water_density: float, atmospheric_bar: float = 1.01325,
                      g: float = 9.80665) -> float:
    """Depth in metres below the surface from absolute pressure in bar (hydrostatic)."""
    return (p_bar_abs - atmospheric_bar) * 1e5 / (water_density * g)


def depth_to_pressure(depth_m: float, water_density: float, atmospheric_bar: float = 1.01325,
                      g: float = 9.80665) -> float:
    """Absolute pressure in bar at ``depth_m`` metres; inverse of ``pressure_to_depth``."""
    return atmospheric_bar + depth_m * water_density * g / 1e5
