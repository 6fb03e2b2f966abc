"""common.realtime: SCHED_FIFO for the event loop's thread only, a refusal reported (never
raised), and values outside [0, 99] refused by name."""

from __future__ import annotations

import logging
import os
import re
import struct
import threading

import pytest

from common import realtime
from common.realtime import RealtimeConfig, RealtimeState, enter_realtime, set_loop_priority
from vehicle.params import CONFIG_DIR

VEHICLE = CONFIG_DIR / "girona500.toml"


def thread_policies(pid: int) -> dict[int, tuple[int, int]]:
    """{tid: (rt_priority, policy)} from /proc (stat fields 40 and 41)."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()   # fields[0] is field 3
        out[int(tid)] = (int(fields[37]), int(fields[38]))
    return out


def in_thread(fn):
    """Run ``fn`` in a thread of its own (the test runner's thread keeps its scheduling)."""
    box = {}

    def body():
        box["tid"] = threading.get_native_id()
        box["out"] = fn()
    t = threading.Thread(target=body)
    t.start()
    t.join(10)
    return box


def test_zero_is_normal_scheduling_and_asks_nothing(monkeypatch):
    def boom(*a):
        raise AssertionError("no syscall for priority 0")
    monkeypatch.setattr(os, "sched_setscheduler", boom)
    s = set_loop_priority(0)
    assert (s.policy, s.priority, s.refused) == ("other", 0, None)


@pytest.mark.parametrize("bad", [-1, 100, 1e300, 2.0, True, "50", None])
def test_out_of_range_or_wrong_type_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r"realtime priority = .* is outside \[0, 99\]"):
        set_loop_priority(bad)


def test_granted_for_the_calling_thread_only_and_not_inherited():
    """Granted (root or CAP_SYS_NICE): the kernel has this thread under FIFO, a thread it starts
    afterwards under normal scheduling. Refused: the report says why, nothing changed."""
    seen = {}

    def body():
        s = set_loop_priority(3)
        child = threading.Thread(target=lambda: seen.setdefault("child", threading.get_native_id()))
        child.start()
        seen["policies"] = thread_policies(os.getpid())
        child.join()
        return s
    box = in_thread(body)
    s, pol = box["out"], seen["policies"]
    if s.policy == "fifo":
        assert s.priority == 3 and s.refused is None
        assert pol[box["tid"]] == (3, os.SCHED_FIFO)
        if seen["child"] in pol:   # still alive when /proc was read
            assert pol[seen["child"]] == (0, os.SCHED_OTHER)
    else:
        assert s.refused and "EPERM" in s.refused and "LimitRTPRIO=3" in s.refused, s
        assert pol[box["tid"]][1] == os.SCHED_OTHER
    # the test runner's own thread is untouched either way
    assert pol[threading.get_native_id()][1] == os.SCHED_OTHER


def test_a_refusal_is_one_warning_and_normal_scheduling(monkeypatch, caplog, tmp_path):
    def eperm(*a):
        raise PermissionError(1, "Operation not permitted")
    monkeypatch.setattr(os, "sched_setscheduler", eperm)
    monkeypatch.setattr(realtime, "_rtprio_limit", lambda: "0")
    monkeypatch.setattr(realtime, "CPU_LATENCY_DEVICE", str(tmp_path / "missing"))
    monkeypatch.setattr("common.clock.settle_heap", lambda: None)   # no gc.freeze in the test process
    with caplog.at_level(logging.INFO):
        st = enter_realtime(RealtimeConfig(priority=50, cpu_latency=0.0), logging.getLogger("t"))
    assert st.to_json() == {"requested": 50, "policy": "other", "priority": 0,
                            "refused": "EPERM: needs CAP_SYS_NICE or RLIMIT_RTPRIO >= 50 (now 0; systemd: "
                                       "LimitRTPRIO=50)",
                            "cpu_latency": {"requested_us": 0, "granted": False,
                                            "refused": f"{tmp_path / 'missing'}: No such file or directory"}}
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 2 and "real-time priority 50 refused" in warnings[0], warnings
    assert "CPU latency request of 0 us refused" in warnings[1], warnings
    st.close()


def test_the_latency_request_is_written_held_and_given_back(tmp_path):
    """The binary form the kernel reads (a native s32 in microseconds), kept open until close."""
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    req = realtime.CpuLatencyRequest(25e-6, device=str(dev))
    assert req.held and req.granted and dev.read_bytes() == struct.pack("=i", 25)
    fd = req.fd
    os.fstat(fd)   # open
    req.close()
    assert not req.held and req.to_json() == {"requested_us": 25, "granted": True, "refused": None}
    with pytest.raises(OSError):
        os.fstat(fd)


def test_close_gives_the_thread_its_scheduling_back():
    def body():
        st = RealtimeState(RealtimeConfig(priority=2), logging.getLogger("t"))
        during = os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK
        st.close()
        return st, during, os.sched_getscheduler(0)
    st, during, after = in_thread(body)["out"]
    if st.scheduling.policy == "fifo":
        assert during == os.SCHED_FIFO
    assert after == os.SCHED_OTHER


@pytest.mark.parametrize("text, error", [
    ("cpu_latency = -0.5", "-1 (no request) or >= 0 s"),
    ("cpu_latency = \"-1 ms\"", "-1 (no request) or >= 0 s"),
    ("priority = 100", "priority"),
    ("priority = 1.5", "priority"),
    ("nice = 5", "nice"),
])
def test_the_config_table_refuses_by_name(tmp_path, text, error):
    from common.tomlconf import ConfigError
    from hil.config import load_bridge_config

    p = tmp_path / "hil.toml"
    p.write_text(f'[bridge]\nvehicle = "{VEHICLE}"\n[bridge.realtime]\n{text}\n')
    with pytest.raises(ConfigError, match=re.escape(error)) as e:
        load_bridge_config(p)
    assert "bridge.realtime" in str(e.value)


def test_the_daemon_config_takes_the_same_table(tmp_path):
    from onboard.runtime.config import load_config

    src = (CONFIG_DIR / "girona500.toml").read_text()
    p = tmp_path / "g.toml"
    p.write_text(src + f'\n[runtime]\nenvironment = "{CONFIG_DIR / "tank.toml"}"\n'
                       '[runtime.realtime]\npriority = 40\ncpu_latency = "0 us"\n')
    rt = load_config(p).runtime.runtime.realtime
    assert rt == RealtimeConfig(priority=40, cpu_latency=0.0)
