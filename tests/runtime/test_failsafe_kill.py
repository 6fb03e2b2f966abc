"""The daemon SIGKILLed while driving: every ESC stops by itself within its command timeout.

Three processes, real time: the ESC emulator (``auv emulate thrusters --tcp 0``, a socketcand
server), the daemon with its thrusters pointed at that server as hardware (the other devices
emulated), and this test as a passive python-can socketcand client decoding RawCommand (from the
daemon, node 10) and esc.Status (from the ESCs, nodes 20-24). After the SIGKILL, the last
RawCommand seen + the ESC command timeout (100 ms) + one status period (10 Hz) + the socketcand
relay latency bounds when every ESC reports rpm 0.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

can = pytest.importorskip("can")

from drivers.thrusters.dronecan_codec import CanFrame, EscStatus, RawCommand, TransferReassembler  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
COMMAND_TIMEOUT = 0.1      # sim_backends.thrusters.EscBankConfig.command_timeout default
STATUS_PERIOD = 0.1        # status_rate 10 Hz
RELAY_SLACK = 0.15         # socketcand relay (settle + TCP) and scheduling on a loaded 2-core VM
ESC_NODES = (20, 21, 22, 23, 24)


class Observer(threading.Thread):
    """A python-can socketcand client: every decoded transfer with its perf_counter time."""

    def __init__(self, host: str, port: int):
        super().__init__(daemon=True)
        self.bus = can.Bus(interface="socketcand", host=host, port=port, channel="can0")
        self.ra = TransferReassembler()
        self.log: list[tuple[float, int, object]] = []
        self.lock = threading.Lock()
        self.running = True

    def run(self) -> None:
        while self.running:
            try:
                msg = self.bus.recv(0.05)
            except Exception:  # noqa: BLE001 - the server went away at the end
                return
            if msg is None:
                continue
            t = time.perf_counter()
            rx = self.ra.feed(CanFrame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id), t)
            if rx is not None:
                with self.lock:
                    self.log.append((t, rx.source_node_id, rx.message))

    def snapshot(self):
        with self.lock:
            return list(self.log)

    def close(self) -> None:
        self.running = False
        self.join(2.0)
        try:
            self.bus.shutdown()
        except Exception:  # noqa: BLE001
            pass


def _stop(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)


def test_sigkill_of_the_daemon_stops_every_esc_within_the_command_timeout(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    emu = subprocess.Popen([sys.executable, "-m", "onboard.cli", "emulate", "thrusters", "--tcp", "0"],
                           cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    daemon = None
    obs = None
    try:
        line = emu.stdout.readline()
        assert line, emu.stderr.read()
        port = json.loads(line)["port"]                  # socketcand:127.0.0.1:PORT/can0
        host, rest = port.split(":", 1)[1].rsplit(":", 1)
        tcp_port = int(rest.split("/", 1)[0])

        cfg_dir = tmp_path / "config"
        cfg_dir.mkdir()
        shutil.copy(ROOT / "config" / "tank.toml", cfg_dir / "tank.toml")
        text = (ROOT / "config" / "girona500.toml").read_text()
        (cfg_dir / "g500.toml").write_text(
            text + f'\n[devices.thrusters]\nbackend = "hardware"\nport = "{port}"\n')

        obs = Observer(host, tcp_port)
        obs.start()
        daemon = subprocess.Popen([sys.executable, "-m", "onboard.cli", "run", "--config", str(cfg_dir / "g500.toml"),
                                   "--emulated", "--no-zenoh", "--no-record", "--duration", "60"],
                                  cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

        def commands():
            return [(t, m) for t, src, m in obs.snapshot() if src == 10 and isinstance(m, RawCommand)]

        t0 = time.monotonic()
        while len(commands()) < 40:                      # ~2 s of 20 Hz commands reached the ESCs
            if daemon.poll() is not None:
                pytest.fail(daemon.stderr.read().decode()[-3000:])
            assert time.monotonic() - t0 < 60, "no RawCommand from the daemon on the bus"
            time.sleep(0.1)
        time.sleep(1.0)

        t_kill = time.perf_counter()
        os.kill(daemon.pid, signal.SIGKILL)
        assert daemon.wait(10) == -signal.SIGKILL
        time.sleep(COMMAND_TIMEOUT + STATUS_PERIOD + RELAY_SLACK + 0.5)

        log = obs.snapshot()
        cmds = [(t, m) for t, src, m in log if src == 10 and isinstance(m, RawCommand)]
        t_last = cmds[-1][0]
        assert t_last <= t_kill + 0.05                    # nothing commands the ESCs after the kill
        assert t_kill - t_last < 0.05 + RELAY_SLACK        # it was commanding at 20 Hz until killed
        bound = t_last + COMMAND_TIMEOUT + STATUS_PERIOD + RELAY_SLACK
        status = [(t, src, m) for t, src, m in log if isinstance(m, EscStatus)]
        assert {src for _, src, _ in status} == set(ESC_NODES)
        for node in ESC_NODES:
            after = [(t, m) for t, src, m in status if src == node and t > t_last]
            zero = [t for t, m in after if m.rpm == 0]
            assert zero, (node, after[:5])
            assert zero[0] <= bound, (node, zero[0] - t_last)
            # and it stays stopped: every later status says 0
            assert all(m.rpm == 0 for t, m in after if t >= zero[0])
        driving = {src for t, src, m in status if t < t_last - 0.2 and m.rpm != 0}
        first_zero = {node: min(t for t, src, m in status if src == node and t > t_last and m.rpm == 0) - t_last
                      for node in ESC_NODES}
        print(json.dumps({"escs_nonzero_before_kill": sorted(driving),
                          "last_command_before_kill_s": t_kill - t_last,
                          "rpm0_after_last_command_s": first_zero,
                          "last_command": list(cmds[-1][1].cmd)}))
    finally:
        if daemon is not None and daemon.poll() is None:
            daemon.kill()
            daemon.wait(10)
        if obs is not None:
            obs.close()
        _stop(emu)
