"""``auv hil`` on its own: its first line, its links, its ``cmd/fault`` (the daemon's rules: fresh
time stamps, increasing sequence numbers, only its devices), its recording, its clean stop, and
the refusals that keep data safe (an existing ``--write-config`` file, a link directory in use).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.common.test_realtime import thread_policies
from tests.hil.pair import ROOT, VEHICLE, Pair, Proc

pytestmark = pytest.mark.timeout(200)


def query(topics, payload: dict) -> dict:
    """One raw ``cmd/fault`` query, stamped by the caller (to forge replays and stale stamps)."""
    replies = list(topics.sess.get(f"auv/{VEHICLE}/cmd/fault", payload=json.dumps(payload).encode(), timeout=3.0))
    assert replies, "no reply"
    r = replies[0]
    return json.loads((r.ok or r.err).payload.to_bytes())


def test_bridge_serves_records_takes_faults_and_stops_cleanly(tmp_path):
    pair = Pair(tmp_path)
    rec = tmp_path / "bridge.mcap"
    try:
        bridge, info = pair.spawn_bridge(pair.bridge_args(True, "--rt-priority", "3", record=rec))
        assert set(info["ports"]) == {"micron", "dvl", "ahrs", "depth", "thrusters"}
        for dev in ("micron", "dvl", "ahrs", "depth"):
            link = pair.links / dev
            assert info["ports"][dev] == str(link) and os.readlink(link) == info["served"][dev]
            assert info["served"][dev].startswith("/dev/pts/")
        assert info["ports"]["thrusters"] == f"socketcand:127.0.0.1:{pair.can_port}/can0"
        assert info["zenoh"] == [pair.bridge_ep] and info["daemon_zenoh"] == pair.daemon_ep
        text = pair.config.read_text()
        assert f'listen = ["{pair.daemon_ep}"]' in text and pair.bridge_ep not in text.split("\n[", 1)[1]

        top = pair.subscribe(pair.bridge_ep, "sim/truth", "faults/injected", "sim/esc", "sim/timing")
        top.wait("sim/truth", lambda m: True, 20, "sim/truth", (bridge,))
        now = time.time()
        base = {"device": "dvl", "kind": "stall", "duration": 0.5, "source": "test", "nonce": 7}
        ok = query(top, {**base, "seq": 10, "t": now})
        assert ok["ok"] and ok["fault"]["kind"] == "stall", ok
        replay = query(top, {**base, "seq": 10, "t": now})
        assert not replay["ok"] and "replayed" in replay["error"], replay
        stale = query(top, {**base, "seq": 11, "t": now - 60})
        assert not stale["ok"] and "stale command" in stale["error"], stale
        bad = query(top, {**base, "seq": 12, "t": now, "kind": "melt"})
        assert not bad["ok"] and "melt" in bad["error"], bad
        top.wait("faults/injected", lambda m: m["fault"]["device"] == "dvl", 5, "faults/injected", (bridge,))
        # the shore tool, unchanged, against the bridge's endpoint
        p = subprocess.run([sys.executable, "-m", "cli", "fault", "ahrs", "freeze", "--duration", "0.5",
                            "--connect", pair.bridge_ep], cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert p.returncode == 0 and json.loads(p.stdout.splitlines()[-1])["ok"], p.stdout + p.stderr
        top.wait("sim/timing", lambda m: m["devices"]["ahrs"]["written"], 5, "sim/timing", (bridge,))
        esc = top.wait("sim/esc", lambda m: True, 5, "sim/esc", (bridge,))
        assert len(esc["escs"]) == 5 and all(e["rpm"] == 0 and not e["armed"] for e in esc["escs"])
        # --rt-priority: the event loop's thread (the main thread, tid = pid) alone under FIFO
        policies = thread_policies(bridge.p.pid)
        truth = top.get("sim/truth")[-1]
        # held at the start pose until the first RawCommand (no vehicle computer yet)
        assert truth["eta"]["north"] == 4.0 and truth["eta"]["down"] == 1.0, truth

        bridge.p.send_signal(signal.SIGINT)
        assert bridge.p.wait(20) == 0, bridge.stderr()[-3000:]
        time.sleep(0.2)
        summary = json.loads(bridge.all_lines[-1])
    finally:
        pair.close()
    assert summary["stopped_by"] == "SIGINT" and summary["faults_accepted"] == 2, summary
    sched = summary["realtime"]
    if sched["policy"] == "fifo":
        assert sched == {"requested": 3, "policy": "fifo", "priority": 3, "refused": None, "cpu_latency": None}
        assert policies.pop(bridge.p.pid) == (3, os.SCHED_FIFO)
        assert policies and all(p == (0, os.SCHED_OTHER) for p in policies.values()), policies
    else:   # not permitted here: reported, and the bridge ran at normal scheduling
        assert "EPERM" in sched["refused"] and "real-time priority 3 refused" in bridge.stderr(), sched
        assert policies[bridge.p.pid] == (0, os.SCHED_OTHER)
    assert summary["commands_rejected"]["cmd/fault"], summary
    assert not any((pair.links / d).is_symlink() for d in ("micron", "dvl", "ahrs", "depth"))
    from common.mcaplog import read_messages
    topics = {t for t, _, _ in read_messages(rec)}
    assert topics == {f"auv/{VEHICLE}/{k}" for k in ("sim/truth", "faults/injected", "sim/esc", "sim/timing")}, topics
    # the bridge's recording validates against its registry schemas like the daemon's
    from messages.topics import decoder
    for topic, _, msg in read_messages(rec):
        suffix = topic.split("/", 2)[2]
        assert decoder(suffix).decode(json.dumps(msg).encode()) is not None
    assert summary["publish_errors"] == 0 and summary["recording"]["not_recorded"] == 0, summary


def test_write_config_and_link_dir_refusals(tmp_path):
    pair = Pair(tmp_path)
    pair.config.write_text("# mine\n")
    try:
        first = Proc(pair.bridge_args(True), tmp_path / "first.err")
        assert first.p.wait(60) == 2
        err = first.stderr().strip().splitlines()
        assert err == [f"auv: error: {pair.config}: exists; give --force to replace it"], err
        assert pair.config.read_text() == "# mine\n"
        vehicle = Proc([*pair.bridge_args(False), "--write-config", str(ROOT / "config" / "girona500.toml"),
                        "--force"], tmp_path / "vehicle.err")
        assert vehicle.p.wait(60) == 2 and "an input of the bridge" in vehicle.stderr(), vehicle.stderr()

        bridge, _ = pair.start_bridge("--force")
        assert "backend = \"hardware\"" in pair.config.read_text()
        other = Pair(tmp_path)           # other ports, the same link directory
        second = Proc(other.bridge_args(False), tmp_path / "second.err")
        assert second.p.wait(60) == 2
        assert "in use by another auv hil" in second.stderr() and "Traceback" not in second.stderr()
        assert bridge.alive()
    finally:
        pair.close()
