"""The daemon SIGKILLed mid-mission: the bridge's ESCs stop by themselves within their command
timeout, and the bridge keeps running.

The ESC bank's state is read from the bridge (``sim/esc`` over zenoh, 10 Hz): ``last_command_t``
is when each ESC received its last RawCommand (bridge clock), ``rpm`` what it turns now. Every
ESC reports rpm 0 no later than ``t_last + command_timeout + one sim/esc period`` (+ a little
slack for a loaded machine), stays at 0, and the bridge's plant keeps publishing its truth.
"""

from __future__ import annotations

import time

import pytest

from tests.hil.pair import Pair, nav_valid

pytestmark = pytest.mark.timeout(200)

SLACK = 0.05


def test_sigkill_of_the_daemon_stops_the_bridges_escs_within_their_command_timeout(tmp_path):
    from world.emulators.thrusters import EscBankConfig

    timeout = EscBankConfig().command_timeout      # the written config sets no emulator options
    pair = Pair(tmp_path)
    try:
        bridge, _ = pair.start_bridge()
        daemon = pair.start_daemon()
        sim = pair.subscribe(pair.bridge_ep, "sim/esc", "sim/truth")
        top = pair.subscribe(pair.daemon_ep, "nav/state")
        top.wait("nav/state", nav_valid, 60, "valid navigation", (bridge, daemon))
        acks = top.command("mission", {"action": "start", "dof": "north", "amplitude": 2.0, "hold": 0.2})
        assert acks and acks[0]["ok"], acks
        sim.wait("sim/esc", lambda m: any(abs(e["rpm"]) >= 100 for e in m["escs"]), 30,
                 "an ESC spinning", (bridge, daemon))
        time.sleep(0.3)
        t_kill = time.perf_counter()
        daemon.kill()
        time.sleep(timeout + 1.5)
        esc = sim.get("sim/esc")
        truth = sim.get("sim/truth")
        assert bridge.alive(), bridge.stderr()[-3000:]
        period = 1.0 / 10.0                         # [bridge] esc_rate
        t_last = max(e["last_command_t"] for e in esc[-1]["escs"])
        # commanding at 20 Hz until killed (a command already on its way arrives after the
        # kill: SIGKILL, the socket and the bridge's own scheduling take up to SLACK)
        assert t_kill - 0.25 < t_last <= t_kill + SLACK, (t_last - t_kill)
        before = [m for m in esc if m["t"] <= t_last]
        assert any(abs(e["rpm"]) >= 100 for e in before[-1]["escs"]), before[-1]
        after = [m for m in esc if m["t"] > t_last]
        stopped = [m for m in after if all(e["rpm"] == 0 and not e["armed"] for e in m["escs"])]
        assert stopped, after[:3]
        print(f"rpm 0 on every ESC {stopped[0]['t'] - t_last:.3f} s after the last RawCommand, "
              f"{t_kill - t_last:.3f} s before the kill")
        assert stopped[0]["t"] <= t_last + timeout + period + SLACK, stopped[0]["t"] - t_last
        later = [m for m in after if m["t"] >= stopped[0]["t"]]
        assert all(e["rpm"] == 0 for m in later for e in m["escs"])
        assert esc[-1]["command_timeouts"] >= 1
        # the plant goes on, with no thrust
        tail = [m for m in truth if m["t_sample"] > t_last + timeout + 0.5]
        assert len(tail) >= 15 and all(s == 0.0 for s in tail[-1]["setpoints"]), tail[-1:]
        assert pair.procs[0].stop() == 0, bridge.stderr()[-3000:]
    finally:
        pair.close()
