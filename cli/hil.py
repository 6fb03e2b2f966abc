"""``auv hil``: the HIL bridge command (the simulated vehicle behind real ports; docs/hil.md)."""

from __future__ import annotations

import asyncio
import os
import signal
import time
from pathlib import Path
from typing import Optional

import typer

from common.clock import run_realtime
from cli.options import (config_option, default_log_level, emit_json, endpoint_option, fail, num_option,
                         rt_priority_option, seed_option)
from common.tomlconf import ConfigError

MAX_DURATION_S = 1e7


def _overrides(serve: list[str], listen: Optional[str], daemon_listen: Optional[str], seed: Optional[int],
               truth_rate: Optional[float], rt_priority: Optional[int] = None) -> dict:
    """The command line as bridge-config values (validated by the same loader as the file)."""
    out: dict = {}
    for item in serve:
        name, sep, spec = item.partition("=")
        if not sep or not name or not spec:
            raise typer.BadParameter(f"--serve {item!r}: expected DEVICE=SPEC, e.g. dvl=tcp:0")
        out.setdefault("devices", {}).setdefault(name.strip().lower(), {})["serve"] = spec
    if listen is not None:
        out.setdefault("zenoh", {})["listen"] = [listen]
    if daemon_listen is not None:
        out.setdefault("daemon", {})["listen"] = daemon_listen
    if seed is not None:
        out.setdefault("bridge", {})["seed"] = seed
    if truth_rate is not None:
        out.setdefault("bridge", {})["truth_rate"] = truth_rate
    if rt_priority is not None:
        out.setdefault("bridge", {}).setdefault("realtime", {})["priority"] = rt_priority
    return out


def _validate_daemon_config(path: Path) -> None:
    """The written file must load as the daemon loads it, with a port for every device."""
    from onboard.runtime.config import load_config
    from onboard.runtime.devices import check_ports

    try:
        check_ports(load_config(path), {})
    except (ConfigError, ValueError) as e:
        fail(f"the daemon config the bridge would write is not valid: {e}", 1)


def _inputs(loaded) -> list[Path]:
    return [p for p in (loaded.path, loaded.vehicle_path, loaded.environment_path) if p is not None]


def _record_path(out: Optional[Path], no_record: bool, directory: str, force: bool) -> Optional[Path]:
    if no_record:
        return None
    path = out or Path(directory) / f"hil-{time.strftime('%Y%m%d-%H%M%S')}.mcap"
    if path.exists() and not force:
        fail(f"{path}: exists; give --force to replace the recording")
    return path


async def _serve(loaded, record: Optional[Path], link_dir: str, write_config: Optional[Path], force: bool,
                 duration: Optional[float]) -> dict:
    """Start the bridge, write the daemon config, print the ports; run until stopped."""
    from hil.bridge import Bridge
    from hil.daemon_config import render, write_new

    try:
        bridge = Bridge(loaded, record=record, link_dir=link_dir or None)
    except ValueError as e:  # emulator options, fault schedule
        fail(str(e))
    loop = asyncio.get_running_loop()
    for sig, why in ((signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM")):
        loop.add_signal_handler(sig, bridge.stop, why)
    try:
        ports = await bridge.start()
        if write_config is not None:
            text = render(loaded, bridge.ports, bridge.links.links if bridge.links else {}, loaded.config.zenoh.listen)
            write_new(write_config, text, force=force, validate=_validate_daemon_config, protected=_inputs(loaded))
    except BaseException:
        await bridge.shutdown()
        raise
    emit_json({"bridge": "auv hil", "pid": os.getpid(), "vehicle": bridge.vehicle_id, "ports": ports,
               "served": bridge.ports, "zenoh": list(loaded.config.zenoh.listen),
               "daemon_zenoh": loaded.config.daemon.listen,
               "link_dir": str(bridge.links.dir) if bridge.links else None,
               "config": str(write_config) if write_config else None, "record": str(record) if record else None})
    return await bridge.run(duration)


def hil_command(
    config: Optional[Path] = config_option(None, help="bridge config (default: config/hil.toml)"),
    vehicle: Optional[Path] = typer.Option(None, "--vehicle-config", "--vehicle", metavar="FILE",
                                           help="vehicle file (default: the bridge config's) (--vehicle: deprecated)"),
    write_config: Optional[Path] = typer.Option(None, "--write-config", metavar="FILE",
                                                help="write the daemon config for this bridge: auv run --config PATH"),
    force: bool = typer.Option(False, "--force", help="replace an existing --write-config file or --out recording"),
    link_dir: Optional[str] = typer.Option(None, "--link-dir", metavar="DIR",
                                           help="stable links DIR/<device> to the ptys "
                                                "(default: the bridge config's link_dir; \"\" = none)"),
    listen: Optional[str] = endpoint_option(None, "--listen", help="the bridge's zenoh endpoint (tcp/127.0.0.1:7448)"),
    daemon_listen: Optional[str] = endpoint_option(None, "--daemon-listen",
                                                help="the written config's zenoh endpoint (tcp/127.0.0.1:7447)"),
    serve: Optional[list[str]] = typer.Option(None, "--serve", metavar="DEVICE=SPEC",
                                              help="DEVICE=SPEC, e.g. dvl=tcp:0 (repeat)"),
    out: Optional[Path] = typer.Option(None, "--out", metavar="FILE", help="MCAP recording of truth, ESCs and faults "
                                                           "(default: runs/hil-<time>.mcap)"),
    no_record: bool = typer.Option(False, "--no-record", help="do not record"),
    duration: Optional[float] = num_option(None, "--duration", lo=0, hi=MAX_DURATION_S, lo_open=True, unit="s",
                                           help="stop after this many seconds (default: until signalled)"),
    seed: Optional[int] = seed_option("plant and sensor-noise seed (default: the bridge config's)"),
    truth_rate: Optional[float] = num_option(None, "--truth-rate", lo=1, hi=1000, unit="Hz",
                                             help="sim/truth rate (default: the bridge config's)"),
    rt_priority: Optional[int] = rt_priority_option("SCHED_FIFO priority of the bridge's event loop thread, "
                                                    "0 = normal (default: the bridge config's bridge.realtime.priority)"),
) -> None:
    """The HIL bridge: the simulated vehicle, in real time, behind the ports a vehicle computer
    opens. Prints one JSON line with every device's port first and a JSON summary last;
    SIGINT/SIGTERM stop it. See docs/hil.md."""
    from hil.config import DEFAULT_PATH, load_bridge_config
    from hil.daemon_config import WriteConfigError, check_target
    from hil.links import LinkDirError

    default_log_level("info")
    try:
        loaded = load_bridge_config(config or DEFAULT_PATH, vehicle=vehicle,
                                    overrides=_overrides(serve or [], listen, daemon_listen, seed, truth_rate,
                                                        rt_priority))
        record = _record_path(out, no_record, loaded.config.bridge.record_directory, force)
        if write_config is not None:
            check_target(write_config, force, _inputs(loaded))
        links = loaded.config.bridge.link_dir if link_dir is None else link_dir
        summary = run_realtime(_serve(loaded, record, links, write_config, force, duration))
    except (ConfigError, WriteConfigError, LinkDirError) as e:
        fail(str(e))
    emit_json(summary)
