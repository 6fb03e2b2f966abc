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
