"""The ``auv`` command line. Subcommands import their parts lazily, so ``auv --help`` is fast
and shore tools never load the runtime."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Optional

import typer

from common.tomlconf import ConfigError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="auv-onboard: Girona500 onboard runtime, simulator and HIL bridge.")
config_app = typer.Typer(no_args_is_help=True, help="Inspect configuration.")
app.add_typer(config_app, name="config")

DEFAULT_VEHICLE = Path("config/girona500.toml")
DEFAULT_TANK = Path("config/tank.toml")


def _cfg_path(p: Path) -> Path:
    if p.exists() or p.is_absolute():
        return p
    from vehicle.params import CONFIG_DIR
    alt = CONFIG_DIR / p.name
    return alt if alt.exists() else p


def _floats(text: Optional[str], n: int, name: str, lo: float | None = None, hi: float | None = None):
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise typer.BadParameter(f"{name}: expected {n} comma-separated numbers, got {text!r}")
    if len(vals) != n:
        raise typer.BadParameter(f"{name}: expected {n} values, got {len(vals)}")
    for v in vals:
        if lo is not None and not lo <= v <= hi:
            raise typer.BadParameter(f"{name}: {v} is outside [{lo}, {hi}]")
    return vals


def _fail(msg: str, code: int = 2) -> None:
    typer.echo(f"auv: error: {msg}", err=True)
    raise typer.Exit(code)


@app.command()
def sim(
    duration: float = typer.Option(..., help="simulated seconds"),
    setpoints: Optional[str] = typer.Option(None, help="s1,...,s5 in [-1, 1]: surge port, surge stbd, heave bow, heave stern, sway"),
    wrench: Optional[str] = typer.Option(None, help="X,Y,Z,K,M,N body wrench (N, N m) instead of thrusters"),
    lockstep: bool = typer.Option(False, "--lockstep", help="virtual time, as fast as possible, reproducible"),
    as_json: bool = typer.Option(False, "--json", help="print a JSON summary as the last line"),
    out: Optional[Path] = typer.Option(None, help="record ground truth to this MCAP file"),
    vehicle: Path = typer.Option(DEFAULT_VEHICLE, help="vehicle config"),
    tank: Path = typer.Option(DEFAULT_TANK, help="environment config"),
    seed: Optional[int] = typer.Option(None, help="random seed (default: from the environment config)"),
) -> None:
    """Open-loop simulator run with constant thruster setpoints or a constant body wrench."""
    from sim_backends.openloop import run_open_loop
    from vehicle.params import load_environment, load_vehicle

    if duration <= 0 or duration > 1e6:
        raise typer.BadParameter("--duration must be in (0, 1e6] s")
    if setpoints is not None and wrench is not None:
        raise typer.BadParameter("give --setpoints or --wrench, not both")
    try:
        v = load_vehicle(_cfg_path(vehicle))
        e = load_environment(_cfg_path(tank))
    except ConfigError as err:
        _fail(str(err))
    sp = _floats(setpoints, len(v.thrusters), "--setpoints", -1.0, 1.0)
    wr = _floats(wrench, 6, "--wrench")
    summary = run_open_loop(v, e, duration, setpoints=sp, wrench=wr, lockstep=lockstep, out=out, seed=seed)
    if as_json:
        typer.echo(json.dumps(summary))
    else:
        f = summary["final"]
        typer.echo(f"simulated {summary['simulated_s']:.2f} s in {summary['wall_s']:.3f} s wall "
                   f"({summary['real_time_factor']:.0f}x real time)")
        typer.echo("eta (N, E, D, roll, pitch, yaw): " + ", ".join(f"{x:+.4f}" for x in f["eta"]))
        typer.echo("nu  (u, v, w, p, q, r):          " + ", ".join(f"{x:+.4f}" for x in f["nu"]))
        if out:
            typer.echo(f"recorded {summary['recorded_messages']} messages to {out}")


DEVICE_NAMES = ("micron", "dvl", "ahrs", "depth", "thrusters")
_EXTRA = {"allow_extra_args": True, "ignore_unknown_options": True}


def _device(name: str) -> str:
    if name not in DEVICE_NAMES:
        raise typer.BadParameter(f"unknown device {name!r}; one of {', '.join(DEVICE_NAMES)}")
    return name


@app.command(context_settings=_EXTRA)
def probe(
    ctx: typer.Context,
    device: str = typer.Argument(..., help="micron | dvl | ahrs | depth | thrusters"),
    port: str = typer.Argument(..., help="/dev/ttyUSB0, /dev/pts/N, socket://host:port, or a CAN port "
                                         "(virtual:ch, socketcan:can0, socketcand:host:port/can0)"),
    count: int = typer.Option(0, help="stop after N messages (0 = until Ctrl-C)"),
    timeout: float = typer.Option(10.0, help="fail if nothing is decoded within this many seconds"),
    setpoints: Optional[str] = typer.Option(None, help="thrusters: s1,...,s5 in [-1, 1] (default all 0)"),
) -> None:
    """Open a device, run its host sequence and print each decoded message as a JSON line.

    Device options follow as --key value (e.g. --range-m 20 --step "0.9 deg")."""
    import asyncio

    from onboard.probe import parse_options, probe as run_probe

    _device(device)
    try:
        opts = parse_options(list(ctx.args))
        sp = None
        if device == "thrusters":
            sp = _floats(setpoints, 5, "--setpoints", -1.0, 1.0) or [0.0] * 5
        elif setpoints is not None:
            raise typer.BadParameter("--setpoints is for the thrusters")
        rc = asyncio.run(run_probe(device, port, count, timeout, opts, sp))
    except ConfigError as err:
        _fail(str(err))
    raise typer.Exit(rc)


@app.command(context_settings=_EXTRA)
def emulate(
    ctx: typer.Context,
    device: str = typer.Argument(..., help="micron | dvl | ahrs | depth | thrusters"),
    pty: bool = typer.Option(False, "--pty", help="serve on a new pseudo-terminal (its path is printed)"),
    tcp: Optional[int] = typer.Option(None, "--tcp", help="serve on this TCP port of 127.0.0.1 (0 = any); "
                                                          "thrusters: a socketcand server"),
    motion: str = typer.Option("still", help="still | turn | circle"),
    yaw_rate: float = typer.Option(0.1, help="rad/s for --motion turn/circle"),
    surge: float = typer.Option(0.3, help="m/s for --motion circle"),
    seed: int = typer.Option(0, help="noise seed"),
    vehicle: Path = typer.Option(DEFAULT_VEHICLE, help="vehicle config (sensor mounts)"),
    tank: Path = typer.Option(DEFAULT_TANK, help="environment config (walls, start pose)"),
) -> None:
    """Run one device emulator standalone until stopped. Prints {"device", "port"} first.

    Emulator options follow as --key value (e.g. --replies-per-send 1 --noise 0.002)."""
    import asyncio

    from onboard.probe import emulate as run_emulate, parse_options

    _device(device)
    if motion not in ("still", "turn", "circle"):
        raise typer.BadParameter("--motion must be still, turn or circle")
    try:
        opts = parse_options(list(ctx.args))
        rc = asyncio.run(run_emulate(device, pty, tcp, motion, yaw_rate, surge, seed, opts,
                                     _cfg_path(vehicle), _cfg_path(tank)))
    except ConfigError as err:
        _fail(str(err))
    raise typer.Exit(rc)


@config_app.command("show")
def config_show(
    as_json: bool = typer.Option(False, "--json", help="JSON output"),
    vehicle: Path = typer.Option(DEFAULT_VEHICLE, help="vehicle config"),
    tank: Path = typer.Option(DEFAULT_TANK, help="environment config"),
) -> None:
    """Print the effective configuration (SI units) and the matrices derived from it."""
    from common.tomlconf import to_dict
    from vehicle.model import VehicleModel
    from vehicle.params import load_environment, load_vehicle

    try:
        v = load_vehicle(_cfg_path(vehicle))
        e = load_environment(_cfg_path(tank))
    except ConfigError as err:
        _fail(str(err))
    m = VehicleModel(v)
    doc = {
        "vehicle": to_dict(v),
        "environment": to_dict(e),
        "derived": {
            "weight_n": m.W, "buoyancy_n": m.B, "net_buoyancy_n": m.B - m.W,
            "thrust_configuration_matrix": m.T.round(12).tolist(),
            "mass_matrix": m.M.round(12).tolist(),
            "thruster_names": list(m.thruster_names),
        },
    }
    if as_json:
        typer.echo(json.dumps(doc, indent=2))
    else:
        from rich.console import Console
        from rich.pretty import Pretty
        Console().print(Pretty(doc))


def main() -> None:
    try:
        app()
    except ConfigError as err:  # pragma: no cover - commands catch their own
        typer.echo(f"auv: error: {err}", err=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
