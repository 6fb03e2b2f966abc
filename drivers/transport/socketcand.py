"""An asyncio socketcand client in rawmode: on the event loop, no threads, nothing blocking.

:meth:`SocketcandClient.connect` opens the TCP connection and runs the handshake (design.md,
"python-can socketcand, measured")::

    server: < hi >
    client: < open BUS >      server: < ok >
    client: < rawmode >       server: < ok >

all within ``timeout`` seconds. Any failure is one :class:`TransportClosed` whose message names
the port and the step: refused, no answer in time ("waiting for < hi >"), closed by the server,
refused with ``< error ... >``, or answered with something else. A server that accepts and
never speaks costs the caller ``timeout`` seconds of waiting, not a frozen loop. Unlike
python-can's client, it frames what it reads (:mod:`drivers.transport.socketcand_codec`), so
frames sent right behind the rawmode ``< ok >`` are kept, not a handshake error.

In rawmode :meth:`recv` returns each ``< frame >`` (the codec's :class:`Frame`, with the
server's time stamp); ``< error ... >`` (error frames, complaints), ``< echo >``, ``< ok >`` and
commands the codec does not model are counted in :class:`SocketcandClientStats` and skipped;
what the framer drops is in ``framer.stats``. :meth:`send` writes ``< send ... >`` and raises
TransportClosed once the connection is lost, or when the server has taken none of our bytes for
``send_timeout`` seconds (it stopped reading). One task reads (``recv``), any may send.
"""

from __future__ import annotations

import asyncio
import socket
from collections import deque
from dataclasses import asdict, dataclass
from typing import Sequence

from drivers.transport.errors import TransportClosed
from drivers.transport.socketcand_codec import (Error, Frame, Hi, Message, Ok, Open, Rawmode, Send,
                                                encode, make_framer)

CONNECT_TIMEOUT = 3.0
SEND_TIMEOUT = 1.0


@dataclass
class SocketcandClientStats:
    frames_in: int = 0
    frames_out: int = 0
    errors_in: int = 0     # < error ... > in rawmode: error frames, or the server complaining
    ignored: int = 0       # < echo >, < ok >, commands the codec does not model
    last_error: str | None = None  # the text of the last < error ... >

    def as_dict(self) -> dict:
        return asdict(self)


class SocketcandClient:
    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter, url: str,
                 send_timeout: float = SEND_TIMEOUT):
        self.reader, self.writer, self.url = reader, writer, url
        self.send_timeout = send_timeout
        self.framer = make_framer()
        self.stats = SocketcandClientStats()
        self.closed = False
        self._pending: deque[Message] = deque()

    @classmethod
    async def connect(cls, host: str, port: int, bus: str, *, url: str | None = None,
                      timeout: float = CONNECT_TIMEOUT,
                      send_timeout: float = SEND_TIMEOUT) -> "SocketcandClient":
        url = url or f"socketcand:{host}:{port}/{bus}"
        try:
            open_cmd = Open(bus)
        except ValueError as e:
            raise TransportClosed(f"{url}: {e}") from None
        step = "connecting"
        client: SocketcandClient | None = None
        try:
            async with asyncio.timeout(timeout):
                reader, writer = await asyncio.open_connection(host, port)
                client = cls(reader, writer, url, send_timeout)
                client._nodelay()
                step = "waiting for < hi >"
                await client._expect(Hi, step)
                step = f"waiting for < ok > to < open {bus} >"
                client._write(encode(open_cmd))
                await client._expect(Ok, step)
                step = "waiting for < ok > to < rawmode >"
                client._write(encode(Rawmode()))
                await client._expect(Ok, step)
            return client
        except TimeoutError:
            junk = client.framer.stats.bytes_dropped if client is not None else 0
            why = f"; {junk} bytes that are not socketcand" if junk else ""
            await _abandon(client)
            raise TransportClosed(f"{url}: no socketcand handshake within {timeout:g} s "
                                  f"({step}{why})") from None
        except TransportClosed:
            await _abandon(client)
            raise
        except OSError as e:  # refused, unreachable, reset
            await _abandon(client)
            what = "cannot connect" if step == "connecting" else step
            raise TransportClosed(f"{url}: {what}: {e}") from None
        except BaseException:
            await _abandon(client)
            raise

    def _nodelay(self) -> None:
        sock = self.writer.get_extra_info("socket")
        if sock is not None:
            try:  # a RawCommand should leave at once, not wait for Nagle
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            except OSError:
                pass

    def _write(self, data: bytes) -> None:
        if self.closed or self.writer.is_closing():
            raise TransportClosed(f"{self.url}: connection closed")
        self.writer.write(data)

    async def _expect(self, kind: type, step: str) -> None:
        msg = await self._next(step)
        if isinstance(msg, kind):
            return
        if isinstance(msg, Error):
            raise TransportClosed(f"{self.url}: the server refused ({step}): < error {msg.text} >")
        raise TransportClosed(f"{self.url}: not a socketcand handshake ({step}, got "
                              f"{encode(msg).decode('ascii')[:60]})")

    async def _next(self, step: str | None = None) -> Message:
        while not self._pending:
            try:
                data = await self.reader.read(4096)
            except (OSError, ConnectionError) as e:
                raise TransportClosed(f"{self.url}: {e}" + (f" ({step})" if step else "")) from e
            if not data:
                raise TransportClosed(f"{self.url}: the server closed the connection"
                                      + (f" ({step})" if step else ""))
            self._pending.extend(self.framer.feed(data))
        return self._pending.popleft()

    async def recv(self) -> Frame:
        """The next CAN frame; TransportClosed at the end of the connection."""
        st = self.stats
        while True:
            if self.closed:
                raise TransportClosed(f"{self.url}: closed")
            msg = await self._next()
            if isinstance(msg, Frame):
                st.frames_in += 1
                return msg
            if isinstance(msg, Error):
                st.errors_in += 1
                st.last_error = msg.text
            else:
                st.ignored += 1

    def send_nowait(self, frames: Sequence[tuple[int, bytes, bool]]) -> bool:
        """Write ``< send >`` for each (can_id, data, extended) in one write, without waiting,
        when the socket has taken everything written before (an empty write buffer); False,
        nothing written, when it has not (then :meth:`send` waits, within ``send_timeout``)."""
        if self.closed or self.writer.is_closing() or self.writer.transport.get_write_buffer_size():
            return False
        self._write(b"".join(encode(Send(i, bytes(d), x)) for i, d, x in frames))
        self.stats.frames_out += len(frames)
        return True

    async def send(self, can_id: int, data: bytes, extended: bool = True) -> None:
        """Write one ``< send >``; ValueError for an id or a length CAN cannot carry."""
        self._write(encode(Send(can_id, bytes(data), extended)))
        try:
            async with asyncio.timeout(self.send_timeout):
                await self.writer.drain()
        except TimeoutError:
            raise TransportClosed(f"{self.url}: the server took no bytes for "
                                  f"{self.send_timeout:g} s") from None
        except (OSError, ConnectionError) as e:
            raise TransportClosed(f"{self.url}: send failed: {e}") from e
        self.stats.frames_out += 1

    async def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        self.writer.close()
        try:
            async with asyncio.timeout(1.0):
                await self.writer.wait_closed()
        except (Exception, TimeoutError):  # closing anyway: a reset or a slow peer changes nothing
            pass


async def _abandon(client: SocketcandClient | None) -> None:
    if client is not None:
        await client.close()


__all__ = ["SocketcandClient", "SocketcandClientStats", "CONNECT_TIMEOUT", "SEND_TIMEOUT"]
