"""CAN transports through python-can, chosen by a port string.

===========================================  =================================================
port string                                  python-can interface
===========================================  =================================================
``virtual:<channel>``                        ``virtual`` (in one process; tests, lockstep)
``socketcan:<iface>``                        ``socketcan`` (the vehicle's CAN adapter)
``socketcand:<host>:<port>/<channel>``       ``socketcand`` client (our CAN emulator in another
                                             process serves the protocol on 127.0.0.1)
===========================================  =================================================

python-can's UDP multicast interface is deliberately not offered: it sends onto the LAN.

The virtual bus has no file descriptor, and python-can's Notifier would read it from a thread,
which makes lockstep runs nondeterministic. So virtual buses are read on the event loop:
every send through one of our transports wakes the other local transports on that channel,
and a slow poll (100 ms) picks up frames put on the bus by anything that is not one of our
transports.
Other interfaces are read by a python-can Notifier into the loop.
"""

from __future__ import annotations

import asyncio
import weakref
from dataclasses import dataclass

import can

from drivers.transport.stream import PortError, TransportClosed


@dataclass(frozen=True)
class RxFrame:
    can_id: int
    data: bytes
    is_extended: bool
    timestamp: float  # the receiver's clock, s


def parse_can_port(url: str) -> dict:
    kind, _, rest = url.partition(":")
    if kind == "virtual" and rest:
        return {"interface": "virtual", "channel": rest}
    if kind == "socketcan" and rest:
        return {"interface": "socketcan", "channel": rest}
    if kind == "socketcand" and rest:
        hostport, slash, channel = rest.partition("/")
        host, _, port = hostport.rpartition(":")
        if not slash or not channel or not host or not port.isdigit():
            raise PortError(f"{url}: expected socketcand:<host>:<port>/<channel>")
        return {"interface": "socketcand", "host": host, "port": int(port), "channel": channel}
    raise PortError(f"{url}: unknown CAN port (use virtual:<channel>, socketcan:<iface> or "
                    f"socketcand:<host>:<port>/<channel>)")


_VIRTUAL_PEERS: dict[str, "weakref.WeakSet[CanTransport]"] = {}


class CanTransport:
    # Our own senders wake their peers; the poll only catches frames from anyone else.
    POLL = 0.1

    def __init__(self, url: str, clock=None):
        self.url = url
        self.spec = parse_can_port(url)
        self.clock = clock
        try:
            if self.spec["interface"] == "virtual":
                self.bus = can.Bus(interface="virtual", channel=self.spec["channel"], receive_own_messages=False)
            else:
                self.bus = can.Bus(**self.spec)
        except (can.CanError, OSError) as e:
            raise TransportClosed(f"{url}: {e}") from e
        self.closed = False
        self._event = asyncio.Event()
        self._notifier = None
        self._reader = None
        self.sent = 0
        self.received = 0
        if self.spec["interface"] == "virtual":
            _VIRTUAL_PEERS.setdefault(self.spec["channel"], weakref.WeakSet()).add(self)
        else:
            self._reader = can.AsyncBufferedReader()
            # a short reader timeout: Notifier.stop() joins its thread, which otherwise blocks
            # the loop for up to python-can's default 1 s
            self._notifier = can.Notifier(self.bus, [self._reader], timeout=0.05, loop=asyncio.get_running_loop())

    def _now(self) -> float:
        return self.clock.now() if self.clock is not None else asyncio.get_running_loop().time()

    async def send(self, can_id: int, data: bytes, extended: bool = True) -> None:
        if self.closed:
            raise TransportClosed(f"{self.url}: closed")
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=extended)
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as e:
            raise TransportClosed(f"{self.url}: send failed: {e}") from e
        self.sent += 1
        if self.spec["interface"] == "virtual":
            for peer in list(_VIRTUAL_PEERS.get(self.spec["channel"], ())):
                if peer is not self:
                    peer._event.set()

    def _to_rx(self, m: can.Message) -> RxFrame:
        self.received += 1
        return RxFrame(m.arbitration_id, bytes(m.data), m.is_extended_id, self._now())

    async def recv(self) -> RxFrame:
        """Next frame; raises TransportClosed once closed."""
        while True:
            if self.closed:
                raise TransportClosed(f"{self.url}: closed")
            if self._reader is not None:
                m = await self._reader.get_message()
                if m.is_error_frame:
                    continue
                return self._to_rx(m)
            m = self.bus.recv(0)
            if m is not None:
                return self._to_rx(m)
            self._event.clear()
            try:
                async with asyncio.timeout(self.POLL):  # not wait_for: it can swallow a cancel
                    await self._event.wait()
            except TimeoutError:
                pass

    def recv_nowait(self) -> RxFrame | None:
        if self._reader is not None:
            try:
                m = self._reader.buffer.get_nowait()
            except asyncio.QueueEmpty:
                return None
            return self._to_rx(m)
        m = self.bus.recv(0)
        return self._to_rx(m) if m is not None else None

    async def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._event.set()
        if self._notifier is not None:
            self._notifier.stop()
        self.bus.shutdown()
