"""Thruster link end to end: ThrusterDriver <-> CAN <-> EscBank, on the virtual bus in lockstep
and through the socketcand server in real time; the server's robustness to bad input."""

from __future__ import annotations

import asyncio
import math
import threading
import uuid
from collections import namedtuple

import can
import numpy as np
import pytest

from common.clock import RealClock, run
from drivers.base import DriverState
from messages.sensors import EscOnline, EscStatusSample, NodeStatusSample
from drivers.thrusters.dronecan_codec import (CanFrame, EscStatus, NodeStatus, RawCommand, TransferReassembler,
                                              encode, raw_to_setpoint, setpoint_to_raw)
from drivers.thrusters.driver import ThrusterConfig, ThrusterDriver
from drivers.transport.can import CanTransport
from drivers.registry import DRIVERS
from tests.drivers.loop_watch import LoopWatch, silent_listener
from world.emulators import emulator
from world.socketcand import SocketcandServer, serve_socketcand
from world.emulators.thrusters import EscBank, EscBankConfig, emulator_config
from vehicle.params import load_vehicle

NODES = (20, 21, 22, 23, 24)
SP = (0.5, -0.5, 1.0, -1.0, 0.25)


def channel() -> str:
    return f"thr-{uuid.uuid4().hex[:10]}"


class Monitor:
    """A passive listener on a virtual channel: every decoded transfer with its time."""

    def __init__(self, ch: str, clock):
        self.tr = CanTransport(f"virtual:{ch}", clock)
        self.reasm = TransferReassembler()
        self.log: list[tuple[float, int, object]] = []
        self.task = asyncio.create_task(self._run())

    async def _run(self):
        while True:
            f = await self.tr.recv()
            rx = self.reasm.feed(CanFrame(f.can_id, f.data, f.is_extended), f.timestamp)
            if rx is not None:
                self.log.append((f.timestamp, rx.source_node_id, rx.message))

    async def close(self):
        self.task.cancel()
        try:
            await self.task
        except BaseException:
            pass
        await self.tr.close()


async def cancel(task):
    task.cancel()
    try:
        await task
    except BaseException:
        pass


def test_registry_and_config():
    drv_cls, cfg_cls = DRIVERS["thrusters"].load()
    emu_cls, emu_config = emulator("thrusters")
    assert (drv_cls, cfg_cls, emu_cls) == (ThrusterDriver, ThrusterConfig, EscBank)
    cfg = emu_config(load_vehicle(), None, command_timeout="200 ms", frame_loss=0.1)
    assert cfg.time_constant == pytest.approx(0.2) and cfg.command_timeout == pytest.approx(0.2)
    assert [(e.node_id, e.esc_index) for e in cfg.escs] == list(zip(NODES, range(5)))
    assert ThrusterConfig().esc_node_ids == NODES and ThrusterConfig().command_rate == 20.0
    with pytest.raises(ValueError):
        ThrusterConfig(esc_node_ids=(20, 20, 21))
    with pytest.raises(ValueError):
        ThrusterConfig(node_id=20)
    with pytest.raises(ValueError):
        emu_config(None, None, escs=[{"node_id": 20, "esc_index": 1}])


def test_lockstep_commands_status_timeout_and_faults():
    async def main(clock):
        ch = channel()
        port = f"virtual:{ch}"
        bank = EscBank(None, clock, np.random.default_rng(1), emulator_config(load_vehicle(), None))
        tau, timeout = bank.cfg.time_constant, bank.cfg.command_timeout
        mon = Monitor(ch, clock)
        bank_task = asyncio.create_task(bank.run(port))
        await clock.sleep(0.0123)  # off the tick grid

        # ---- setpoints reach the ESCs and follow the first-order response -----------------
        drv = ThrusterDriver(port, clock)
        events: list = []
        drv.subscribe(events.append)
        drv.set_setpoints((2.0, -0.5, 1.0, -1.0, float("nan")))  # clipped, NaN -> 0
        assert drv.setpoints == (1.0, -0.5, 1.0, -1.0, 0.0)
        drv.set_setpoints(SP)
        t0 = clock.now()
        drv_task = asyncio.create_task(drv.run())
        q = [raw_to_setpoint(setpoint_to_raw(s)) for s in SP]  # int14-quantised commands
        for dt in (0.1, 0.2, 0.5, 1.0):
            await clock.sleep_until(t0 + dt)
            want = [x * (1 - math.exp(-dt / tau)) for x in q]
            assert bank.applied_setpoints() == pytest.approx(want, abs=1e-9)
        await clock.sleep_until(t0 + 2.0)
        assert bank.applied_setpoints() == pytest.approx(q, abs=1e-3)

        cmds = [(t, m) for t, src, m in mon.log if src == 10 and isinstance(m, RawCommand)]
        assert 39 <= len(cmds) <= 42  # 20 Hz
        assert all(m.cmd == tuple(setpoint_to_raw(s) for s in SP) for _, m in cmds)

        # ---- statuses decoded with the right node ids and indexes ------------------------
        st = [e for e in events if isinstance(e, EscStatusSample)]
        ns = [e for e in events if isinstance(e, NodeStatusSample)]
        on = [e for e in events if isinstance(e, EscOnline)]
        assert {(e.node_id, e.esc_index) for e in st} == set(zip(NODES, range(5)))
        assert 90 <= len(st) <= 105  # 5 ESCs x 10 Hz x 2 s
        assert {e.node_id for e in ns} == set(NODES) and all(
            e.health == "ok" and e.mode == "operational" for e in ns)
        assert sorted(e.node_id for e in on) == list(NODES) and all(e.online for e in on)
        last = {e.esc_index: e for e in st}
        for k in range(5):
            assert last[k].rpm == pytest.approx(SP[k] * bank.cfg.max_rpm, abs=5)
            assert 20.0 < last[k].voltage_v <= 24.0 and last[k].error_count == 0
        states = drv.esc_states()
        assert all(states[k]["online"] and states[k]["health"] == "ok" for k in range(5))
        h = drv.health()
        assert h.healthy and h.state == "streaming"
        assert h.counters["commands_sent"] >= 39 and h.counters["transfers"] >= 100
        assert h.counters["bad_crc"] == 0 and h.counters["esc_offline_events"] == 0

        # ---- the driver dies (no graceful stop): every ESC stops by itself ---------------
        t_kill = clock.now() + 0.0271
        await clock.sleep_until(t_kill)
        await cancel(drv_task)
        assert all(abs(s) > 0.2 for s, x in zip(bank.applied_setpoints(), SP) if x)
        t_last = max(t for t, src, m in mon.log if src == 10)
        assert t_kill - t_last < 0.05 + 1e-9
        await clock.sleep_until(t_last + timeout - 0.002)
        assert all(abs(s) > 0.2 for s, x in zip(bank.applied_setpoints(), SP) if x)
        await clock.sleep_until(t_last + timeout + 1e-6)
        assert bank.applied_setpoints() == (0.0,) * 5
        await clock.sleep_until(t_last + timeout + 1.0 / bank.cfg.status_rate + 0.001)
        # the next Status of every ESC already says zero
        after = {}
        for t, src, m in mon.log:
            if isinstance(m, EscStatus) and t > t_last + timeout:
                after.setdefault(src, m)
        assert set(after) == set(NODES) and all(m.rpm == 0 for m in after.values())
        assert bank.counters.command_timeouts == 5

        # ---- an ESC goes silent: offline after 3 s, not before 2.5 s ---------------------
        drv = ThrusterDriver(port, clock)
        events = []
        drv.subscribe(events.append)
        drv.set_setpoints(SP)
        drv_task = asyncio.create_task(drv.run())
        await clock.sleep(1.0)
        assert drv.health().healthy
        t_off = clock.now()
        bank.set_offline(2, True)
        await clock.sleep_until(t_off + 2.5)
        assert not [e for e in events if isinstance(e, EscOnline) and not e.online]
        assert drv.health().healthy
        await clock.sleep_until(t_off + 3.2)
        off = [e for e in events if isinstance(e, EscOnline) and not e.online]
        assert len(off) == 1 and off[0].node_id == 22
        assert 2.9 <= off[0].t - t_off <= 3.06 and off[0].silent_s >= 3.0
        h = drv.health()
        assert not h.healthy and h.state == DriverState.DEGRADED.value
        assert h.counters["esc_offline_events"] == 1 and not drv.esc_states()[2]["online"]
        assert bank.applied_setpoints()[2] == 0.0  # it ignored commands and timed out
        bank.set_offline(2, False)
        t_back = clock.now()
        await clock.sleep(0.5)
        back = [e for e in events if isinstance(e, EscOnline) and e.online and e.t > t_back]
        assert len(back) == 1 and back[0].node_id == 22 and back[0].t - t_back <= 0.15
        assert drv.health().healthy and drv.esc_states()[2]["online"]
        assert bank.applied_setpoints()[2] > 0.5  # commanded again

        # ---- an ESC reports an error ------------------------------------------------------
        bank.set_error(1, True)
        await clock.sleep(1.2)
        h = drv.health()
        assert not h.healthy and drv.esc_states()[1]["health"] == "error"
        assert drv.esc_states()[1]["last_status"].error_count >= 10
        bank.set_error(1, False)
        await clock.sleep(1.2)
        assert drv.health().healthy and drv.esc_states()[1]["health"] == "ok"

        # ---- graceful stop: zeros before closing -------------------------------------------
        n_before = len(mon.log)
        drv.stop()
        await asyncio.wait_for(drv_task, 1.0)
        cmds = [m for _, src, m in mon.log[n_before:] if src == 10 and isinstance(m, RawCommand)]
        assert cmds[-3:] == [RawCommand((0,) * 5)] * 3
        assert all(bank.esc_info(k)["target"] == 0.0 for k in range(5))
        assert drv.state == DriverState.STOPPED and not drv.health().healthy

        await cancel(bank_task)
        await mon.close()

    run(main, lockstep=True)


@pytest.mark.parametrize("command_rate", [20.0, 10.0])
def test_lockstep_one_raw_command_per_control_tick(command_rate):
    """A control loop ticking at 20 Hz (set_setpoints + send_now, as the daemon's tick does)
    with the keep-alive at 20 or 10 Hz: one RawCommand per tick, none in between; a keep-alive
    due at the same instant as a tick does not add a second one. The tick's command is written
    by send_now itself, before the tick hands the loop back."""
    async def main(clock):
        ch = channel()
        mon = Monitor(ch, clock)
        drv = ThrusterDriver(f"virtual:{ch}", clock, ThrusterConfig(command_rate=command_rate))
        drv.set_setpoints(SP)
        task = asyncio.create_task(drv.run())
        ticks = 0
        in_tick = 0
        async for k, _t in clock.ticker(0.05):
            drv.set_setpoints(tuple(s * (1 - 0.01 * k) for s in SP))
            before = drv.counters.commands_sent
            drv.send_now()
            in_tick += drv.counters.commands_sent - before
            ticks += 1
            if ticks == 40:
                break
        await clock.sleep(0.001)  # the last tick's command is on the bus
        sent = drv.counters.commands_sent
        drv.stop()
        await asyncio.wait_for(task, 5.0)
        cmds = [t for t, src, m in mon.log if src == 10 and isinstance(m, RawCommand)]
        await mon.close()
        return ticks, sent, cmds, in_tick

    ticks, sent, cmds, in_tick = run(main, lockstep=True)
    assert sent == ticks + 1   # the session's first command, then one per tick
    assert in_tick == ticks    # each written in its tick (the session was streaming from the first)
    gaps = np.diff(cmds[1:ticks + 1])
    assert gaps == pytest.approx([0.05] * (ticks - 1), abs=1e-6)


def test_lockstep_frame_loss_is_seeded_and_survived():
    def scenario():
        async def main(clock):
            port = f"virtual:{channel()}"
            # 8 % per frame: a two-frame RawCommand is lost ~15 % of the time; five in a row (the
            # 0.1 s ESC timeout at 50 Hz) would make the final-value check a matter of the draw
            bank = EscBank(None, clock, np.random.default_rng(7), EscBankConfig(frame_loss=0.08))
            bank_task = asyncio.create_task(bank.run(port))
            drv = ThrusterDriver(port, clock, ThrusterConfig(command_rate=50.0))
            events: list = []
            drv.subscribe(events.append)
            drv.set_setpoints(SP)
            drv_task = asyncio.create_task(drv.run())
            await clock.sleep(4.0)
            st = drv.health().counters
            fr = drv.health().framer
            applied = bank.applied_setpoints()
            drv.stop()
            await drv_task
            await cancel(bank_task)
            assert bank.counters.frames_lost_out > 0 and bank.counters.frames_lost_in > 0
            assert fr["dropped_frames"] > 0 and st["esc_offline_events"] == 0
            assert {e.node_id for e in events if isinstance(e, EscStatusSample)} == set(NODES)
            assert applied == pytest.approx(SP, abs=2e-3)  # lost commands are repeated
            return [(round(e.t, 9), type(e).__name__, e.node_id) for e in events]
        return run(main, lockstep=True)

    a, b = scenario(), scenario()
    assert a == b and len(a) > 100


class FeedBus:
    """The bank's CAN transport, reduced to what its rx loop reads: frames handed over by hand."""

    def __init__(self):
        self.q: asyncio.Queue = asyncio.Queue()

    async def recv(self):
        return await self.q.get()


RxFrame = namedtuple("RxFrame", "can_id data is_extended timestamp")


def two_masters_traffic(n: int) -> list[CanFrame]:
    """RawCommands from nodes 10 and 12 (1- to 3-frame transfers, every 7th abandoned before its
    last frame), interleaved frame by frame."""
    streams = []
    for node in (10, 12):
        frames = []
        for k in range(n):
            cmd = tuple((node * 131 + k * 37 + 11 * i) % 16000 - 8000 for i in range(4 + k % 6))
            fr = encode(RawCommand(cmd), node, k)
            frames += fr[:-1] if k % 7 == 3 and len(fr) > 1 else fr
        streams.append(frames)
    out = []
    while any(streams):
        for s in streams:
            out += [s.pop(0) for _ in range(min(len(s), 1 + len(out) % 2))]
    return out


@pytest.mark.parametrize("loss, seed", [(0.0, 1), (0.1, 2), (0.3, 3)])
def test_bank_decodes_each_broadcast_once_and_loses_frames_per_esc(loss, seed):
    frames = two_masters_traffic(40)

    # Reference: one receiver per ESC, each frame lost per ESC with the bank's seeded draws
    ref_rng = np.random.default_rng(seed)
    ref_rng.spawn(1)  # the bank spawns its fault generator from it first
    ref = {k: TransferReassembler() for k in range(5)}
    want = {k: [] for k in range(5)}
    for i, f in enumerate(frames):
        for k in range(5):
            if loss > 0 and ref_rng.random() < loss:
                continue
            rx = ref[k].feed(f, 0.0)
            if rx is not None and len(rx.message.cmd) > k:  # ESC 4 ignores 4-value commands
                want[k].append((i, raw_to_setpoint(rx.message.cmd[k])))

    async def main(clock):
        bank = EscBank(None, clock, np.random.default_rng(seed), EscBankConfig(frame_loss=loss))
        bus = FeedBus()
        rx_task = asyncio.create_task(bank._rx_loop(bus))
        got = {k: [] for k in range(5)}
        for i, f in enumerate(frames):
            bus.q.put_nowait(RxFrame(f.can_id, f.data, True, 0.0))
            while bank.counters.frames_in <= i:
                await asyncio.sleep(0)
            for k in range(5):
                info = bank.esc_info(k)
                if info["commands"] > len(got[k]):
                    got[k].append((i, info["target"]))
        await cancel(rx_task)
        return bank, got

    bank, got = run(main, lockstep=True)
    assert got == want
    assert bank._reasm.stats.frames == len(frames)  # each frame reassembled once, not per ESC
    # every complete broadcast decoded once, whatever the ESCs lost
    assert bank.counters.transfers_in == bank._reasm.stats.transfers == 70
    if loss == 0:
        assert [len(w) for w in want.values()] == [70] * 4 + [56]
    else:
        assert bank.counters.frames_lost_in > 0 and all(len(w) < 70 for w in want.values())


# --------------------------------------------------------------------------- socketcand


class BenchThread:
    """The emulator side (socketcand server + ESC bank) on its own loop in a thread, as
    ``auv emulate`` would run it in its own process."""

    def __init__(self, ch: str, **bank_kw):
        self.ch = ch
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()
        self.bank_kw = bank_kw
        self.tasks: list[asyncio.Task] = []

    def _result(self, coro, timeout: float = 30.0):
        fut = asyncio.run_coroutine_threadsafe(coro, self.loop)
        try:
            return fut.result(timeout)
        except TimeoutError:  # diagnostics for a wedged emulator loop
            import faulthandler
            import sys
            faulthandler.dump_traceback(sys.stderr)
            for t in asyncio.all_tasks(self.loop):
                t.print_stack(file=sys.stderr)
            raise

    def call(self, fn, timeout=30.0):
        async def wrap():
            return fn()
        return self._result(wrap(), timeout)

    def start(self, port: int = 0) -> int:
        async def setup():
            clock = RealClock()
            self.bank = EscBank(None, clock, np.random.default_rng(3), EscBankConfig(**self.bank_kw))
            self.tasks.append(asyncio.create_task(self.bank.run(f"virtual:{self.ch}")))
            return await self._serve(port)
        return self._result(setup())

    async def _serve(self, port: int) -> int:
        ready = asyncio.get_running_loop().create_future()
        self.server_task = asyncio.create_task(serve_socketcand(self.ch, port=port, ready=ready))
        self.tasks.append(self.server_task)
        return await ready

    def kill_server(self):
        async def kill():
            self.server_task.cancel()
            await asyncio.gather(self.server_task, return_exceptions=True)
        self._result(kill())

    def restart_server(self, port: int) -> int:
        return self._result(self._serve(port))

    def close(self):
        async def teardown():
            for t in self.tasks:
                t.cancel()
            await asyncio.gather(*self.tasks, return_exceptions=True)
        try:
            self._result(teardown())
        finally:
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(10.0)
            self.loop.close()


async def wait_until(pred, timeout: float, step: float = 0.02) -> bool:
    deadline = asyncio.get_running_loop().time() + timeout
    while asyncio.get_running_loop().time() < deadline:
        if pred():
            return True
        await asyncio.sleep(step)
    return pred()


def test_socketcand_real_time_link():
    bench = BenchThread(channel())
    try:
        port = bench.start()

        async def main(clock):
            drv = ThrusterDriver(f"socketcand:127.0.0.1:{port}/can0", clock)
            events: list = []
            drv.subscribe(events.append)
            drv.set_setpoints(SP)
            task = asyncio.create_task(drv.run())
            try:
                assert await wait_until(lambda: all_escs_answer(events), 15.0), drv.health()
                applied = await asyncio.to_thread(bench.call, bench.bank.applied_setpoints)
                assert applied == pytest.approx(SP, abs=0.01)
                assert await wait_until(lambda: {e.node_id for e in events
                                                 if isinstance(e, NodeStatusSample)} == set(NODES), 5.0)
                assert await wait_until(lambda: drv.health().healthy, 5.0)
                assert drv.health().counters["bad_crc"] == 0

                # the emulator goes away: detected at the end of the stream (or by the next
                # send), refused while it is gone, reconnected when it is back
                await asyncio.to_thread(bench.kill_server)
                assert await wait_until(lambda: not drv.health().healthy, 5.0), drv.health()
                assert await wait_until(lambda: drv.counters.connect_failures >= 1, 5.0)
                assert "cannot connect" in drv.health().last_error
                await asyncio.to_thread(bench.restart_server, port)
                n = len(events)
                assert await wait_until(lambda: drv.counters.connects >= 2 and any(
                    isinstance(e, EscStatusSample) for e in events[n:]), 10.0), drv.health()
                assert await wait_until(lambda: drv.health().healthy, 5.0), drv.health()
            finally:
                drv.stop()
                await asyncio.wait_for(task, 5.0)
            info = await asyncio.to_thread(bench.call, lambda: [bench.bank.esc_info(k) for k in range(5)])
            assert all(i["target"] == 0.0 for i in info)  # the zeros of stop() arrived
            assert drv.counters.commands_sent > 10

        run(main, lockstep=False)
    finally:
        bench.close()


def all_escs_answer(events) -> bool:
    last = {}
    for e in events:
        if isinstance(e, EscStatusSample):
            last[e.node_id] = e
    return len(last) == 5 and all(abs(last[n].rpm - SP[k] * 3000) < 30 and last[n].esc_index == k
                                  for k, n in enumerate(NODES))


def test_socketcand_silent_server_then_a_real_one():
    """A server that accepts and never answers: run() keeps retrying, health says why, the
    loop keeps ticking; the real server (its own loop, in a thread) then comes up on the same
    port and the ESC bank answers."""
    lst = silent_listener()
    port = lst.getsockname()[1]
    bench = BenchThread(channel())

    async def main(clock):
        cfg = ThrusterConfig(open_timeout=0.5, reconnect_initial=0.1, reconnect_max=0.2)
        drv = ThrusterDriver(f"socketcand:127.0.0.1:{port}/can0", clock, cfg)
        events: list = []
        drv.subscribe(events.append)
        drv.set_setpoints(SP)
        watch = LoopWatch(clock)
        task = asyncio.create_task(drv.run())
        try:
            assert await wait_until(lambda: drv.counters.connect_failures >= 3
                                    and drv.state == DriverState.DISCONNECTED, 10.0), drv.health()
            h = drv.health()
            assert not h.healthy and h.state == "disconnected" and not task.done()
            assert h.last_error == (f"connect: socketcand:127.0.0.1:{port}/can0: no socketcand "
                                    f"handshake within 0.5 s (waiting for < hi >)")
            w = await watch.stop()
            lst.close()
            await asyncio.to_thread(bench.start, port)
            assert await wait_until(lambda: all_escs_answer(events), 15.0), drv.health()
            assert await wait_until(lambda: drv.health().healthy, 5.0), drv.health()
            assert drv.counters.connects == 1 and drv.counters.connect_failures >= 3
        finally:
            drv.stop()
            await asyncio.wait_for(task, 5.0)
        return w, drv.counters.connect_failures

    try:
        w, failures = run(main, lockstep=False)
    finally:
        lst.close()
        bench.close()
    print(f"\n  driver vs silent server: {failures} failed opens; ticker {w.ticks}/{w.expected} "
          f"ticks, largest step {w.max_jump} period(s)")
    w.assert_kept_ticking()


def test_socketcand_malformed_input_and_clients():
    async def main(clock):
        ch = channel()
        srv = SocketcandServer(ch)
        port = await srv.start()
        bus = CanTransport(f"virtual:{ch}", None)

        async def client():
            r, w = await asyncio.open_connection("127.0.0.1", port)
            assert await asyncio.wait_for(r.readuntil(b">"), 5) == b"< hi >"
            return r, w

        async def say(w, r, text, want=None):
            w.write(text)
            await w.drain()
            if want is not None:
                assert await asyncio.wait_for(r.readuntil(b">"), 5) == want

        # a client that sends garbage, then a valid session
        r, w = await client()
        for junk in (b"hello", b"< send 1004060A 1 00 >", b"< open >", b"<<< >", b"< \xff\xfe >",
                     b"x" * 2000, b"< " + b"y" * 3000 + b" >", b">>>"):
            await say(w, r, junk)
        await say(w, r, b"< open can0 >", b"< ok >")
        await say(w, r, b"< rawmode >", b"< ok >")
        await say(w, r, b"< echo >", b"< echo >")
        for bad in (b"< send 1004060A 9 0 0 0 0 0 0 0 0 0 >", b"< send ZZZ 1 00 >",
                    b"< send 1004060A 2 1 >", b"< send 1004060A 1 100 >", b"< send 123456789 0 >",
                    b"< send 800 0 >", b"< frobnicate >", b"<>", b"< open can1 >"):
            await say(w, r, bad)
        await say(w, r, b"< add 1 0 123 1 11 >")
        await say(w, r, b"< send 1004060A 8 e8 c 63 c0 0 3f df c3 >< send 123 2 a b >")
        m1, m2 = await asyncio.wait_for(bus.recv(), 5), await asyncio.wait_for(bus.recv(), 5)
        assert (m1.can_id, m1.data, m1.is_extended) == (0x1004060A, bytes.fromhex("e80c63c0003fdfc3"), True)
        assert (m2.can_id, m2.data, m2.is_extended) == (0x123, b"\x0a\x0b", False)
        assert srv.stats.malformed >= 15 and srv.stats.unsupported == 1 and srv.stats.client_errors == 0

        # bus -> client, and a second client's frame to the first (never echoed to its sender)
        await asyncio.sleep(srv.settle + 0.05)
        await bus.send(0x10040A15, bytes(12))  # a CAN FD length socketcand cannot carry: skipped
        await bus.send(0x10040A14, b"\x01\x02\xc0")
        line = await asyncio.wait_for(r.readuntil(b">"), 5)
        assert line.startswith(b"< frame 10040A14 ") and line.endswith(b" 0102C0 >")
        assert srv.stats.frames_unsendable == 1
        r2, w2 = await client()
        await say(w2, r2, b"< open can0 >", b"< ok >")
        await say(w2, r2, b"< rawmode >", b"< ok >")
        await say(w2, r2, b"< send 7FF 0 >")
        line = await asyncio.wait_for(r.readuntil(b">"), 5)
        assert line.startswith(b"< frame 7FF ") and line.endswith(b"  >")
        assert (await asyncio.wait_for(bus.recv(), 5)).can_id == 0x7FF
        with pytest.raises(asyncio.TimeoutError):
            await asyncio.wait_for(r2.readuntil(b">"), 0.3)

        # abrupt disconnects, mid-command and in the middle of traffic
        w.write(b"< send 1004060A 8 e8 c 6")
        w.close()
        w2.transport.abort()
        await asyncio.sleep(0.2)
        for _ in range(20):
            await bus.send(0x10040A14, b"\xc0")
        assert await wait_until(lambda: srv.stats.active == 0, 5.0)

        # python-can's own client still gets served afterwards (its handshake blocks: thread)
        pc = await asyncio.to_thread(can.Bus, interface="socketcand", host="127.0.0.1",
                                     port=port, channel="can0")
        try:
            await asyncio.to_thread(pc.send, can.Message(arbitration_id=0x1001550A,
                                                         data=bytes.fromhex("7b00000000341206")))
            got = await asyncio.wait_for(bus.recv(), 5)
            assert got.can_id == 0x1001550A and got.data == bytes.fromhex("7b00000000341206")
            await asyncio.sleep(srv.settle + 0.05)
            await bus.send(0x1001550B, b"\x11\x22")
            msg = await asyncio.to_thread(pc.recv, 5.0)
            assert msg is not None and msg.arbitration_id == 0x1001550B and msg.data == b"\x11\x22"
        finally:
            await asyncio.to_thread(pc.shutdown)
        assert srv.stats.client_errors == 0 and srv.stats.connections == 3
        await srv.close()
        await bus.close()

    run(main, lockstep=False)


# ------------------------------------------------------------------------------------------------
# services (pydronecan's own node drives them in tests/hosts/test_dronecan_node.py)
# ------------------------------------------------------------------------------------------------


def test_lockstep_restart_is_silent_stops_the_motor_and_comes_back_from_flash():
    from drivers.thrusters import dronecan_services as svc

    async def main(clock):
        ch = channel()
        bank = EscBank(None, clock, np.random.default_rng(1), EscBankConfig(restart_time=0.5))
        mon = Monitor(ch, clock)
        host = CanTransport(f"virtual:{ch}", clock)
        replies = svc.ServiceReassembler(frozenset({100}))
        task = asyncio.create_task(bank.run(f"virtual:{ch}"))
        await clock.sleep(0.05)
        tid = iter(range(1000))

        async def ask(sid, node, req):
            for f in svc.ServiceTransfer(sid, True, 100, node, next(tid) & 31, 16, req.to_payload()).frames():
                await host.send(f.can_id, f.data, True)
            while True:
                f = await asyncio.wait_for(host.recv(), 1.0)
                t = replies.feed(CanFrame(f.can_id, f.data, f.is_extended), f.timestamp)
                if t is not None:
                    return t

        async def drive(seconds):
            end = clock.now() + seconds
            while clock.now() < end:
                for f in encode(RawCommand((4000, 4000, 4000, 4000, 0)), 10, next(tid) & 31):
                    await host.send(f.can_id, f.data, True)
                await clock.sleep(0.02)

        got = await ask(svc.GET_SET, 22, svc.GetSetRequest(name="ESC_INDEX", value=4.0))  # a real
        set_resp = svc.GetSetResponse.from_payload(got.payload)
        await ask(svc.GET_SET, 23, svc.GetSetRequest(name="DIRECTION", value=1))  # an integer 0/1
        await drive(1.0)
        def info(i):
            return {**bank.esc_info(i), **bank.esc_params(i)}
        before = info(2), info(3)
        t_restart = clock.now()
        ok = svc.RestartNodeResponse.from_payload(
            (await ask(svc.RESTART_NODE, 22, svc.RestartNodeRequest())).payload).ok
        await drive(0.3)  # commands keep coming: the restarting ESC ignores them
        during = info(2)
        await drive(1.5)
        after = info(2)
        task.cancel()
        await mon.close()
        await host.close()
        return set_resp, before, ok, during, after, mon.log, t_restart, bank.counters

    set_resp, (b2, b3), ok, during, after, log, t_restart, counters = run(main, lockstep=True)
    assert set_resp.value == 4 and set_resp.name == "ESC_INDEX"
    assert b2["params"]["ESC_INDEX"] == 4 and b2["target"] == 0.0  # slot 4 of the command: 0
    assert b3["params"]["DIRECTION"] is True and b3["target"] < -0.4  # reversed
    assert ok and during["restarting"] and during["setpoint"] == 0.0 and during["target"] == 0.0
    assert not after["restarting"] and after["params"]["ESC_INDEX"] == 2  # not saved: flash value
    assert after["target"] > 0.4  # back on its own slot, following the commands again
    quiet = [t for t, src, m in log if src == 22 and t_restart + 0.01 < t < t_restart + 0.5]
    assert quiet == []  # off the bus while it restarts
    ns = [(t, m.uptime_sec) for t, src, m in log if src == 22 and isinstance(m, NodeStatus)
          and t > t_restart + 0.5]
    assert ns and ns[0][1] == 0
    assert counters.restarts == 1 and counters.params_refused == 0
