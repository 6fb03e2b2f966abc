"""Real-time settings of a real-time process: the event loop thread's scheduling, and a CPU
wake-up latency request. Both are opt-in (``[runtime.realtime]`` of the daemon,
``[bridge.realtime]`` of ``auv hil``), held while the loop runs and given back at its end.

``priority`` (1-99) puts the calling thread (the event loop's) under ``SCHED_FIFO`` with
``SCHED_RESET_ON_FORK``: threads and processes it starts later (the default executor,
subprocesses) begin at normal priority instead of inheriting it, and threads started before
it (zenoh's, the MCAP writer) keep theirs. A wake-up at a control deadline then preempts
whatever runs on that CPU at once, where the normal scheduler lets the running task finish
its slice.

``cpu_latency`` (>= 0 s) is a PM QoS request, the one real-time Linux tools make (cyclictest
holds it by default): ``/dev/cpu_dma_latency`` held open with the limit written, so that no
CPU enters an idle state slower to leave than that. ``0 s``: the CPUs poll when idle instead of
halting. On a VM a halted vCPU gives its host core away and wakes cold, maybe elsewhere; on a
vehicle computer deep C-states take tens to hundreds of microseconds to leave. It costs power
(idle CPUs stay busy), so it is for the bench and for vehicles whose budget allows it. The
request is system-wide and lasts while the file is open.

Measured on the HIL bench (docs/hil.md, Timing): the daemon at FIFO 50 and ``cpu_latency = 0``
gave tick-start lateness p99 of 11-71 us, against 90-300 us with FIFO alone and 0.5-1 ms with
neither.

Refusal is not an error: without ``CAP_SYS_NICE`` or an ``RLIMIT_RTPRIO`` of at least the
priority (systemd: ``LimitRTPRIO=``), or without write access to ``/dev/cpu_dma_latency``, the
loop runs without it and the report says why; the caller logs it. The kernel's real-time
throttling (``/proc/sys/kernel/sched_rt_runtime_us``, 95 % by default) still leaves the CPU to
others should the loop ever spin.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass

from common.tomlconf import q

MAX_PRIORITY = 99
CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
NO_REQUEST = -1.0


@dataclass(frozen=True, kw_only=True)
class RealtimeConfig:
    priority: int = q(0, min=0, max=MAX_PRIORITY,
                      doc="SCHED_FIFO priority of the event loop's thread (1-99; 0 = normal scheduling). Needs "
                          "CAP_SYS_NICE or RLIMIT_RTPRIO (systemd: LimitRTPRIO=); refused: one warning")
    cpu_latency: float = q(NO_REQUEST, unit="s", min=NO_REQUEST, max=2000.0,
                           doc="PM QoS request held while running (/dev/cpu_dma_latency): no CPU idle state "
                               "slower to leave than this (\"0 us\": idle CPUs poll; costs power). -1 = no request")

    def __post_init__(self) -> None:
        if NO_REQUEST < self.cpu_latency < 0:
            raise ValueError(f"cpu_latency = {self.cpu_latency:g} s: -1 (no request) or >= 0 s")


@dataclass(frozen=True)
class LoopScheduling:
    requested: int            # 0: normal scheduling asked for
    policy: str               # "fifo" or "other": what the thread runs under now
    priority: int             # its real-time priority (0 under "other")
    refused: str | None = None

    def to_json(self) -> dict:
        return {"requested": self.requested, "policy": self.policy, "priority": self.priority,
                "refused": self.refused}

    def describe(self) -> str:
        if self.refused is not None:
            return (f"real-time priority {self.requested} refused ({self.refused}): the event loop runs "
                    f"at normal scheduling")
        return f"event loop thread under SCHED_FIFO at priority {self.priority}"


def set_loop_priority(priority: int) -> LoopScheduling:
    """SCHED_FIFO at ``priority`` for the calling thread; 0 leaves it as it is."""
    if isinstance(priority, bool) or not isinstance(priority, int) or not 0 <= priority <= MAX_PRIORITY:
        raise ValueError(f"realtime priority = {priority!r} is outside [0, {MAX_PRIORITY}]")
    if priority == 0:
        return LoopScheduling(0, "other", 0)
    if not hasattr(os, "SCHED_FIFO"):
        return LoopScheduling(priority, "other", 0, refused="no SCHED_FIFO on this platform")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(priority))
    except PermissionError:
        limit = _rtprio_limit()
        return LoopScheduling(priority, "other", 0,
                              refused=f"EPERM: needs CAP_SYS_NICE or RLIMIT_RTPRIO >= {priority} "
                                      f"(now {limit}; systemd: LimitRTPRIO={priority})")
    except OSError as e:
        return LoopScheduling(priority, "other", 0, refused=f"{e.strerror or e}")
    return LoopScheduling(priority, "fifo", os.sched_getparam(0).sched_priority)


def _rtprio_limit() -> str:
    try:
        import resource

        soft, _hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
    except (ImportError, AttributeError, OSError):
        return "unknown"
    return "unlimited" if soft == resource.RLIM_INFINITY else str(soft)


class CpuLatencyRequest:
    """A PM QoS CPU latency request: held while the file is open (the kernel drops it on close,
    and at process exit whatever happens)."""

    def __init__(self, seconds: float, device: str | None = None):
        device = device or CPU_LATENCY_DEVICE
        self.requested_us = int(round(seconds * 1e6))
        self.fd: int | None = None
        self.granted = False
        self.refused: str | None = None
        try:
            fd = os.open(device, os.O_WRONLY | os.O_CLOEXEC)
        except OSError as e:
            self.refused = f"{device}: {e.strerror or e}"
            return
        try:
            os.write(fd, struct.pack("=i", self.requested_us))   # the binary form: a native s32, in us
        except OSError as e:
            os.close(fd)
            self.refused = f"{device}: {e.strerror or e}"
            return
        self.fd, self.granted = fd, True

    @property
    def held(self) -> bool:
        return self.fd is not None

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def to_json(self) -> dict:
        return {"requested_us": self.requested_us, "granted": self.granted, "refused": self.refused}


class RealtimeState:
    """What a real-time loop was granted; :meth:`close` gives it back (the thread's previous
    scheduling, the latency request), so a loop run inside a longer process (tests, the bench)
    leaves nothing behind."""

    def __init__(self, cfg: RealtimeConfig, log):
        self._old = (os.sched_getscheduler(0), os.sched_getparam(0)) if hasattr(os, "sched_getscheduler") else None
        self.scheduling = set_loop_priority(cfg.priority)
        self.latency = CpuLatencyRequest(cfg.cpu_latency) if cfg.cpu_latency >= 0 else None
        if self.scheduling.refused is not None:
            log.warning("%s", self.scheduling.describe())
        elif self.scheduling.policy == "fifo":
            log.info("%s", self.scheduling.describe())
        if self.latency is not None:
            if self.latency.refused is not None:
                log.warning("CPU latency request of %d us refused (%s): CPUs idle as usual",
                            self.latency.requested_us, self.latency.refused)
            else:
                log.info("CPU latency request held: idle states slower than %d us off", self.latency.requested_us)

    def to_json(self) -> dict:
        return {**self.scheduling.to_json(), "cpu_latency": self.latency.to_json() if self.latency else None}

    def close(self) -> None:
        if self.latency is not None:
            self.latency.close()
        if self.scheduling.policy == "fifo" and self._old is not None:
            try:
                os.sched_setscheduler(0, *self._old)
            except OSError:
                pass   # dropping a real-time policy is always allowed; nothing else to do


def enter_realtime(cfg: RealtimeConfig, log) -> RealtimeState:
    """A real-time loop is up: settle the heap (``common.clock.settle_heap``), then take the
    settings asked for, logging what was granted (a refusal as a warning)."""
    from common.clock import settle_heap

    settle_heap()
    return RealtimeState(cfg, log)


__all__ = ["CpuLatencyRequest", "LoopScheduling", "MAX_PRIORITY", "RealtimeConfig", "RealtimeState",
           "enter_realtime", "set_loop_priority"]
