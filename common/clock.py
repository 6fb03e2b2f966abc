"""Clocks: one interface, two implementations.

* :class:`RealClock` - monotonic wall time (``time.perf_counter``). Sleeps re-check the clock
  after waking, because loop timers (uvloop's especially) may fire up to ~1 ms early.
* :class:`LockstepClock` - virtual time for an event loop made by :func:`new_lockstep_loop`.
  That loop's selector never waits: when nothing is runnable and no file descriptor is ready,
  virtual time jumps to the next timer. Work then runs as fast as it can, and the sequence of
  events depends only on the program and its seed, so runs are reproducible bit for bit. Bytes
  must move through in-loop transports (see ``drivers/transport``), since traffic in flight
  inside the kernel is invisible to the loop.

Periodic work uses :meth:`Clock.ticker`, which schedules on absolute deadlines ``t0 + k*period``
so that periods do not drift, and counts overruns instead of bunching late ticks.
"""

from __future__ import annotations

import asyncio
import selectors
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, AsyncIterator, Awaitable, Callable, Coroutine, TypeVar

R = TypeVar("R")


class Clock(ABC):
    @abstractmethod
    def now(self) -> float:
        """Seconds on this clock's time base (monotonic; virtual in lockstep)."""

    @abstractmethod
    async def sleep_until(self, t: float, precise: bool = False) -> None:
        """Sleep until ``t``. ``precise`` (real time): spin through the last millisecond rather
        than trust the loop's timer granularity (costs CPU: for the control loop only)."""

    async def sleep(self, dt: float) -> None:
        await self.sleep_until(self.now() + dt)

    @property
    @abstractmethod
    def lockstep(self) -> bool: ...

    def ticker(self, period: float, start: float | None = None, precise: bool = False) -> "Ticker":
        return Ticker(self, period, start, precise)


@dataclass
class TickStats:
    ticks: int = 0
    overruns: int = 0      # deadlines skipped because the work ran past them
    max_late: float = 0.0  # worst lateness of a tick, s


class Ticker:
    """``async for k, deadline in clock.ticker(0.01): ...`` on absolute deadlines."""

    def __init__(self, clock: Clock, period: float, start: float | None = None, precise: bool = False):
        if period <= 0:
            raise ValueError("period must be > 0")
        self.clock, self.period, self.precise = clock, period, precise
        self.t0 = clock.now() if start is None else start
        self.k = 0
        self.stats = TickStats()

    def __aiter__(self) -> "Ticker":
        return self

    @property
    def next_deadline(self) -> float:
        """The deadline being waited for (between ticks), or the last one (during a tick)."""
        return self.t0 + self.k * self.period

    def shift(self, dt: float) -> None:
        """Move every deadline after the one being waited for by ``dt`` s (phase alignment)."""
        self.t0 += dt

    async def __anext__(self) -> tuple[int, float]:
        self.k += 1
        deadline = self.t0 + self.k * self.period
        now = self.clock.now()
        if now > deadline + self.period:
            missed = int((now - deadline) // self.period)
            self.k += missed
            self.stats.overruns += missed
            deadline = self.t0 + self.k * self.period
        await self.clock.sleep_until(deadline, self.precise)
        late = self.clock.now() - deadline
        if late > self.stats.max_late:
            self.stats.max_late = late
        self.stats.ticks += 1
        return self.k, deadline


class RealtimeEventLoop(asyncio.SelectorEventLoop):
    """The real-time loop: ``select()`` takes its timeout in microseconds, where epoll (the
    default) rounds it up to whole milliseconds, so timers wake within the kernel's timer slack
    (tens of microseconds) instead of up to 1 ms late. With a few dozen descriptors (ports,
    sockets, zenoh's wake-up pipe) select's cost is no concern."""

    fine_timers = True

    def __init__(self) -> None:
        super().__init__(selectors.SelectSelector())


class RealClock(Clock):
    lockstep = False  # type: ignore[assignment]

    def now(self) -> float:
        return time.perf_counter()

    # ``precise`` sleeps wake this long before the deadline and then hold the loop, busy, until
    # it passes: nothing else can start in that window, so a sensor callback that begins just
    # before the deadline cannot make the tick late. Costs the window in CPU per tick (0.4 ms:
    # 4 % of a core at 100 Hz). A 1 ms window was tried on the HIL bench: tick-start lateness
    # p99 fell from 0.45-1.0 to about 0.1 ms, but the period jitter did not (the tick's own
    # duration varies more), and a DVL ensemble arriving inside the longer window missed the
    # tick it was aligned to (DVL -> RawCommand p99 7.5-9.7 ms instead of 3.4-6). Without fine
    # timers (epoll: whole milliseconds) the window must cover the timer's rounding and yields
    # instead of holding.
    HOLD = 0.0004

    async def sleep_until(self, t: float, precise: bool = False) -> None:
        fine = getattr(asyncio.get_running_loop(), "fine_timers", False)
        window = self.HOLD if fine else 0.0015
        while True:
            rem = t - time.perf_counter()
            if rem <= 0:
                return
            if not precise:
                await asyncio.sleep(rem)  # may wake a little late (or early: the loop re-checks)
            elif rem > window:
                await asyncio.sleep(rem - window)
            elif fine:
                while time.perf_counter() < t:
                    pass
            else:
                await asyncio.sleep(0)


class _LockstepSelector(selectors.DefaultSelector):  # type: ignore[misc,valid-type]
    def __init__(self) -> None:
        super().__init__()
        self.vtime = 0.0
        self.next_deadline = None  # set by the loop: when of its earliest timer

    def select(self, timeout: float | None = None):  # type: ignore[override]
        if timeout is None:
            # Nothing scheduled: only another thread (call_soon_threadsafe) can wake us.
            return super().select(None)
        events = super().select(0)
        if not events and timeout > 0:
            # Jump exactly onto the earliest deadline (adding up timeouts drifts in the last bits,
            # so a tick at 8.0 would run at 7.999999999999851).
            nd = self.next_deadline() if self.next_deadline else None
            self.vtime = nd if nd is not None and nd > self.vtime else self.vtime + timeout
        return events


class LockstepEventLoop(asyncio.SelectorEventLoop):
    """Event loop whose ``time()`` is virtual and advances only at quiescence."""

    def __init__(self, start: float = 0.0) -> None:
        self._lsel = _LockstepSelector()
        self._lsel.vtime = start
        super().__init__(self._lsel)
        self._clock_resolution = 1e-9
        # asyncio keeps its timers in a heap, ``_scheduled`` (CPython implementation detail,
        # stable since 3.4); cancelled handles stay in it, so skip those.
        self._lsel.next_deadline = self._earliest_timer

    def _earliest_timer(self) -> float | None:
        sched = self._scheduled  # type: ignore[attr-defined]
        live = [h.when() for h in sched[:8] if not h.cancelled()] if sched else []
        if sched and not live:
            live = [h.when() for h in sched if not h.cancelled()]
        return min(live) if live else None

    def time(self) -> float:  # noqa: D401 - asyncio API
        return self._lsel.vtime


class LockstepClock(Clock):
    lockstep = True  # type: ignore[assignment]

    def __init__(self, loop: LockstepEventLoop):
        self.loop = loop

    def now(self) -> float:
        return self.loop.time()

    async def sleep_until(self, t: float, precise: bool = False) -> None:
        if t <= self.loop.time():
            await asyncio.sleep(0)
            return
        # call_at on the absolute time: a delay (t - now) re-added to now loses the last bits
        fut = self.loop.create_future()
        h = self.loop.call_at(t, _wake, fut)
        try:
            await fut
        finally:
            h.cancel()


def _wake(fut: asyncio.Future) -> None:
    if not fut.done():
        fut.set_result(None)


def new_lockstep_loop(start: float = 0.0) -> tuple[LockstepEventLoop, LockstepClock]:
    loop = LockstepEventLoop(start)
    return loop, LockstepClock(loop)


def run(main: Callable[[Clock], Coroutine[Any, Any, R]], lockstep: bool, start: float = 0.0) -> R:
    """Run ``main(clock)`` to completion on a fresh loop of the requested kind."""
    if lockstep:
        loop, clock = new_lockstep_loop(start)
        try:
            asyncio.set_event_loop(loop)
            return loop.run_until_complete(main(clock))
        finally:
            try:
                loop.run_until_complete(loop.shutdown_asyncgens())
            finally:
                asyncio.set_event_loop(None)
                loop.close()
    return run_realtime(main(RealClock()))


# Lockstep recordings start here (2026-01-01T00:00:00Z, in ns since the Unix epoch): a fixed,
# documented epoch rather than the wall clock, so two runs of a scenario are byte-identical while
# Foxglove still shows a plausible date (not 1970).
LOCKSTEP_EPOCH_NS = 1_767_225_600_000_000_000


def epoch_ns(clock: Clock) -> int:
    """What to add to ``clock.now()`` (in ns) for nanoseconds since the Unix epoch: the fixed
    :data:`LOCKSTEP_EPOCH_NS` for virtual time, else the wall clock minus the monotonic clock,
    read once (so the recorded times stay monotonic even if the wall clock is stepped)."""
    if clock.lockstep:
        return LOCKSTEP_EPOCH_NS
    return time.time_ns() - int(round(clock.now() * 1e9))


_heap_settled = False


def settle_heap() -> None:
    """Once per process, when a real-time loop is up: collect, then move everything alive into
    the permanent generation (``gc.freeze``), so that the cyclic collector's full passes no
    longer walk the imported modules and the start-up objects (measured: 44-58 ms pauses of
    generation 2, which a 100 Hz control loop cannot absorb)."""
    global _heap_settled
    if _heap_settled:
        return
    import gc

    gc.collect()
    gc.freeze()
    _heap_settled = True


# The GIL is handed between threads every switch interval (5 ms by default): a busy helper
# thread (the MCAP writer, zenoh's callbacks) could hold the event loop off for that long.
REALTIME_SWITCH_INTERVAL = 0.0005


def run_realtime(coro: Coroutine[Any, Any, R]) -> R:
    """Run a coroutine to completion on a fresh :class:`RealtimeEventLoop`, with a short GIL
    switch interval."""
    import sys

    old = sys.getswitchinterval()
    sys.setswitchinterval(min(old, REALTIME_SWITCH_INTERVAL))
    try:
        with asyncio.Runner(loop_factory=RealtimeEventLoop) as runner:
            return runner.run(coro)
    finally:
        sys.setswitchinterval(old)


__all__ = ["Clock", "RealClock", "RealtimeEventLoop", "LockstepClock", "LockstepEventLoop", "new_lockstep_loop",
           "Ticker", "TickStats", "run", "run_realtime", "settle_heap", "Awaitable", "AsyncIterator"]
