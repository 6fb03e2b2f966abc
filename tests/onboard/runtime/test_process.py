"""The daemon as a process: SIGTERM zeroes the thrusters then closes the log; SIGKILL loses at
most about a second of the recording; a crashing driver does not take the daemon down."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader

from common.mcaplog import read_messages
from tests.onboard.runtime.conftest import run_daemon

RUN = [sys.executable, "-m", "cli", "run", "--emulated", "--no-zenoh"]


def start(out, *extra):
    p = subprocess.Popen([*RUN, "--out", str(out), *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:  # wait until it records control ticks
        if out.exists() and out.stat().st_size > 20000:
            return p
        if p.poll() is not None:
            raise RuntimeError(p.stderr.read().decode())
        time.sleep(0.2)
    p.kill()
    raise RuntimeError("daemon did not start recording")


def test_sigterm_zeroes_thrusters_and_closes_the_log(tmp_path):
    out = tmp_path / "term.mcap"
    p = start(out, "--rt-priority", "2")
    time.sleep(3.0)
    p.send_signal(signal.SIGTERM)
    assert p.wait(30) == 0
    sched = json.loads(p.stdout.read().decode().splitlines()[-1])["realtime"]
    assert sched["requested"] == 2 and (sched["policy"], sched["priority"]) in (("fifo", 2), ("other", 0)), sched
    assert (sched["refused"] is None) == (sched["policy"] == "fifo"), sched
    with open(out, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()  # a finished, indexed file
        assert summary is not None and summary.statistics.message_count > 100
    sp = [m for _, _, m in read_messages(out, ["auv/g500/thrusters/setpoints"])]
    assert sp[-1].get("shutdown") and all(v == 0.0 for v in sp[-1]["setpoints"])


def test_sigkill_loses_at_most_about_one_second(tmp_path):
    out = tmp_path / "kill.mcap"
    p = start(out)
    time.sleep(4.0)
    t_kill = time.perf_counter()  # CLOCK_MONOTONIC, the daemon's clock too
    os.kill(p.pid, signal.SIGKILL)
    p.wait(10)
    times = [t for _, t, _ in read_messages(out)]
    assert len(times) > 500
    assert t_kill - max(times) <= 1.0  # flush interval 0.8 s + one tick + scheduling


def test_a_crashing_driver_degrades_its_device_only():
    async def script(v, clock):
        drv = v.daemon.drivers["micron"]
        orig = drv._session
        calls = {"n": 0}

        async def boom():
            calls["n"] += 1
            if calls["n"] == 1:
                raise RuntimeError("driver bug")  # escapes Driver.run: the daemon's supervisor
            await orig()
        drv._session = boom
        await drv.transport.close()  # end the current session: the next one crashes
        await clock.sleep(10.0)
        s = v.daemon.summary()
        return s["driver_crashes"], v.daemon.last_nav.valid, s["ticks"], drv.counters.measurements

    v, (crashes, nav_valid, ticks, n_before_end) = run_daemon(script, duration=15.0)
    assert crashes == {"micron": 1}
    assert nav_valid and ticks > 150          # control kept running
    assert v.daemon.drivers["micron"].state_changes[-1][1] == "stopped"
    assert n_before_end > 0 and any(s == "streaming" for t, s in v.daemon.drivers["micron"].state_changes if t > 5.0)
