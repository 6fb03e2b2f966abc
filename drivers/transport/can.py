"""CAN transports, chosen by a port string.

===========================================  =================================================
port string                                  bus
===========================================  =================================================
``virtual:<channel>``                        python-can ``virtual`` (in one process; tests,
                                             lockstep)
``socketcan:<iface>``                        python-can ``socketcan`` (the vehicle's CAN adapter)
``socketcand:<host>:<port>/<channel>``       our asyncio socketcand client
                                             (:mod:`drivers.transport.socketcand`; a CAN
                                             emulator in another process, or a socketcand daemon)
===========================================  =================================================

python-can's UDP multicast interface is deliberately not offered: it sends onto the LAN.

Open with ``await CanTransport.open(url, clock, timeout=...)``; it never blocks the event loop.
A socketcand port connects and handshakes on the loop under the timeout (python-can's own
client does both with blocking calls and no timeout: a server that accepts and stays silent
would freeze the loop). A socketcan bus is opened in a thread (:mod:`drivers.transport.offloop`)
under the timeout. Every failure is a :class:`TransportClosed` with a one-line reason.

A virtual bus is built on the loop, synchronously (``CanTransport(url, clock)`` works too, for
virtual ports only): lockstep runs cannot wait for threads or sockets. It has no file
descriptor, and python-can's Notifier would read it from a thread, which makes lockstep runs
nondeterministic. So virtual buses are read on the event loop: every send through one of our
transports wakes the other local transports on that channel, and a slow poll (100 ms) picks up
frames put on the bus by anything that is not one of our transports. A frame for another of our
transports whose bus queue is empty goes straight into that transport's inbox, in python-can's
delivery order (its virtual bus deep-copies each frame per receiver through a locked queue: a
tenth of a lockstep run); anyone else on the channel, or a transport with frames still queued,
gets it through python-can's queue as before, so every receiver sees the frames in send order.
A socketcan bus is read by a python-can Notifier on the loop (it watches the bus's socket).
"""

from __future__ import annotations

import asyncio
import collections
import copy
import queue
import time
import weakref
from dataclasses import dataclass
from typing import Sequence

import can

from drivers.transport.errors import PortError, TransportClosed
from drivers.transport.offloop import call_off_loop
from drivers.transport.socketcand import SocketcandClient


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
        if not slash or not channel or not host or not port.isdigit() or not 1 <= int(port) <= 65535:
            raise PortError(f"{url}: expected socketcand:<host>:<port>/<channel>, a port in [1, 65535]")
        return {"interface": "socketcand", "host": host, "port": int(port), "channel": channel}
    raise PortError(f"{url}: unknown CAN port (use virtual:<channel>, socketcan:<iface> or "
                    f"socketcand:<host>:<port>/<channel>)")


_VIRTUAL_PEERS: dict[str, "weakref.WeakSet[CanTransport]"] = {}


class CanTransport:
    # Our own senders wake their peers; the poll only catches frames from anyone else.
    POLL = 0.1
    OPEN_TIMEOUT = 3.0

    def __init__(self, url: str, clock=None, *, backend: can.BusABC | SocketcandClient | None = None):
        """On the loop, for ``virtual:`` ports; :meth:`open` passes the other kinds' opened bus
        or client as ``backend``."""
        self.url = url
        self.spec = parse_can_port(url)
        self.clock = clock
        kind = self.spec["interface"]
        if backend is None:
            if kind != "virtual":
                raise TransportClosed(f"{url}: a {kind} port is opened with "
                                      f"`await CanTransport.open(url, clock)`, off the event loop")
            try:
                backend = can.Bus(interface="virtual", channel=self.spec["channel"],
                                  receive_own_messages=False)
            except (can.CanError, OSError) as e:
                raise TransportClosed(f"{url}: {e}") from e
        self.client = backend if isinstance(backend, SocketcandClient) else None
        self.bus = None if self.client is not None else backend
        self.closed = False
        self._event = asyncio.Event()
        self._inbox: collections.deque[tuple[int, bytes, bool]] = collections.deque()
        self._notifier = None
        self._reader = None
        self.sent = 0
        self.received = 0
        if kind == "virtual":
            _VIRTUAL_PEERS.setdefault(self.spec["channel"], weakref.WeakSet()).add(self)
        elif self.bus is not None:
            self._reader = can.AsyncBufferedReader()
            # a short reader timeout: Notifier.stop() joins a reader thread if it had to start
            # one, which otherwise blocks the loop for up to python-can's default 1 s
            self._notifier = can.Notifier(self.bus, [self._reader], timeout=0.05,
                                          loop=asyncio.get_running_loop())

    @classmethod
    async def open(cls, url: str, clock=None, *, timeout: float = OPEN_TIMEOUT) -> "CanTransport":
        """Open any CAN port without blocking the loop; TransportClosed within ``timeout``."""
        spec = parse_can_port(url)
        kind = spec["interface"]
        if kind == "virtual":
            return cls(url, clock)
        if kind == "socketcand":
            client = await SocketcandClient.connect(spec["host"], spec["port"], spec["channel"],
                                                    url=url, timeout=timeout)
            return cls(url, clock, backend=client)
        try:
            bus = await call_off_loop(
                lambda: can.Bus(interface="socketcan", channel=spec["channel"]),
                timeout=timeout, what=url, dispose=lambda b: b.shutdown())
        except TransportClosed:
            raise
        except (can.CanError, OSError, ValueError) as e:
            raise TransportClosed(f"{url}: cannot open: {e}") from e
        try:
            return cls(url, clock, backend=bus)
        except BaseException:
            bus.shutdown()
            raise

    def _now(self) -> float:
        return self.clock.now() if self.clock is not None else asyncio.get_running_loop().time()

    def send_nowait(self, frames: Sequence[tuple[int, bytes, bool]]) -> bool:
        """Send the (can_id, data, extended) frames of one transfer from synchronous code (the
        control tick): True when they all went out, False, none sent, when they would have to
        wait (a socketcand server that has not taken the previous bytes; then :meth:`send`);
        TransportClosed as :meth:`send`."""
        if self.closed:
            raise TransportClosed(f"{self.url}: closed")
        if self.client is not None:
            if not self.client.send_nowait(frames):
                return False
            self.sent += len(frames)
            return True
        for can_id, data, extended in frames:
            if self.spec["interface"] == "virtual":
                self._send_virtual(can_id, bytes(data), extended)
            else:
                self._send_bus(can_id, data, extended)
        return True

    def _send_bus(self, can_id: int, data: bytes, extended: bool) -> None:
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=extended)
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as e:
            raise TransportClosed(f"{self.url}: send failed: {e}") from e
        self.sent += 1

    async def send(self, can_id: int, data: bytes, extended: bool = True) -> None:
        if self.closed:
            raise TransportClosed(f"{self.url}: closed")
        if self.client is not None:
            await self.client.send(can_id, data, extended)
            self.sent += 1
            return
        if self.spec["interface"] == "virtual":
            self._send_virtual(can_id, bytes(data), extended)
            return
        self._send_bus(can_id, data, extended)

    def _send_virtual(self, can_id: int, data: bytes, extended: bool) -> None:
        """python-can's VirtualBus.send (4.6: every other queue on the channel, in order, a copy
        each), with our own idle peers served through their inbox; see the module doc."""
        peers = [p for p in _VIRTUAL_PEERS.get(self.spec["channel"], ()) if p is not self and not p.closed]
        ours = {id(p.bus.queue): p for p in peers}
        msg = None
        for q in list(getattr(self.bus, "channel", ())):
            if q is self.bus.queue:
                continue
            peer = ours.get(id(q))
            if peer is not None and q.empty():
                peer._inbox.append((can_id, data, extended))
                continue
            if msg is None:
                msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=extended,
                                  channel=self.spec["channel"], is_rx=True)
                msg.timestamp = time.time()
            try:
                q.put_nowait(copy.deepcopy(msg))
            except queue.Full as e:
                raise TransportClosed(f"{self.url}: send failed: a receiver's queue is full") from e
        self.sent += 1
        for peer in peers:
            peer._event.set()

    def _rx(self, can_id: int, data: bytes, extended: bool) -> RxFrame:
        self.received += 1
        return RxFrame(can_id, bytes(data), extended, self._now())

    async def recv(self) -> RxFrame:
        """Next frame; raises TransportClosed once closed."""
        while True:
            if self.closed:
                raise TransportClosed(f"{self.url}: closed")
            if self.client is not None:
                f = await self.client.recv()
                return self._rx(f.can_id, f.data, f.extended)
            if self._reader is not None:
                m = await self._reader.get_message()
                if m.is_error_frame:
                    continue
                return self._rx(m.arbitration_id, m.data, m.is_extended_id)
            if self._inbox:
                return self._rx(*self._inbox.popleft())
            m = self.bus.recv(0)
            if m is not None:
                return self._rx(m.arbitration_id, m.data, m.is_extended_id)
            self._event.clear()
            try:
                async with asyncio.timeout(self.POLL):  # not wait_for: it can swallow a cancel
                    await self._event.wait()
            except TimeoutError:
                pass

    async def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self._event.set()
        if self.client is not None:
            await self.client.close()
            return
        if self._notifier is not None:
            self._notifier.stop()
        self.bus.shutdown()
