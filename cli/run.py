"""``auv run``: the onboard daemon (all in one process, or the control / perception roles)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Optional

import typer

from cli.options import (cfg_path, config_option, default_log_level, dof_list, emit_json, endpoint_option, fail,
                         num_option, out_option, rt_priority_option, tank_option, vehicle_id_option)
from cli.zenohopts import Mode, mode_option
from common.tomlconf import ConfigError

Controller = Literal["velocity", "cascade", "position"]
Role = Literal["all", "control", "perception"]
MissionName = Literal["none", "wall-follow", "wall-survey", "excitation"]
MAX_DURATION_S = 1e7   # about 115 days; without --duration the daemon runs until signalled


def run_daemon(
    config: Path = config_option(),
    tank: Optional[Path] = tank_option(None, "environment for --emulated (default: the config's "
                                             "runtime.environment)"),
    emulated: bool = typer.Option(False, "--emulated", help="emulate every device marked emulated (else: "
                                                             "every device is hardware)"),
    lockstep: bool = typer.Option(False, "--lockstep", help="virtual time (emulated only)"),
    duration: Optional[float] = num_option(None, "--duration", lo=0, hi=MAX_DURATION_S, lo_open=True, unit="s",
                                           help="stop after this many seconds (default: until signalled)"),
    out: Optional[Path] = out_option(None, "MCAP recording (default: <recording.directory>/run-<time>.mcap)"),
    no_record: bool = typer.Option(False, "--no-record", help="do not record"),
    no_zenoh: bool = typer.Option(False, "--no-zenoh", help="run without the zenoh bridge"),
    controller: Optional[Controller] = typer.Option(None, case_sensitive=False, help="default: from config"),
    listen: Optional[list[str]] = endpoint_option(None, "--listen", help="zenoh listen endpoint, e.g. "
                                                  "tcp/127.0.0.1:7447 (repeat for several; default: from config)"),
    connect: Optional[list[str]] = endpoint_option(None, "--connect", help="zenoh endpoint to connect to: a router "
                                                   "of the fleet, or the control daemon for --role perception "
                                                   "(repeat for several); the daemon still listens"),
    mode: Optional[Mode] = mode_option("from config (peer)"),
    vehicle_id: Optional[str] = vehicle_id_option(None, "override vehicle.id"),
    role: Role = typer.Option("all", case_sensitive=False, help="perception and control as separate processes, "
                                                                "talking over zenoh topics only"),
    mission: MissionName = typer.Option("none", case_sensitive=False,
                                        help="wall-follow: Control Scenario II; wall-survey: one lap at a "
                                             "stand-off from the walls ([survey]); excitation: doublets for "
                                             "auv identify (the run ends with it)"),
    excite: str = typer.Option("surge,sway,heave,yaw", "--excite", metavar="DOF,...",
                               help="with --mission excitation: the DoFs"),
    rt_priority: Optional[int] = rt_priority_option("real time: SCHED_FIFO priority of the control loop's "
                                                    "thread, 0 = normal (default: runtime.realtime.priority)"),
) -> None:
    """The onboard daemon. SIGINT/SIGTERM zero the thrusters, then close the recording."""
    import time as _time

    from onboard.runtime.config import load_config

    default_log_level("info")
    if lockstep and not emulated:
        raise typer.BadParameter("--lockstep needs --emulated")
    if lockstep and rt_priority:
        raise typer.BadParameter("--rt-priority is for real time: drop --lockstep")
    try:
        cfg = _with_tank(load_config(cfg_path(config)), tank)
    except ConfigError as err:
        fail(str(err))
    excitation = None
    if mission == "excitation":
        cfg, excitation, duration = _with_excitation(cfg, excite, duration)
    survey = None
    if mission == "wall-survey":
        if role != "all":
            raise typer.BadParameter("--mission wall-survey runs in one process: --role all")
        cfg, survey = _with_survey(cfg)
    cfg = _with_overrides(cfg, listen, connect, vehicle_id, mode, role, rt_priority)
    rt = cfg.runtime
    record = None
    if not no_record and rt.recording.enabled:
        record = out or Path(rt.recording.directory) / f"run-{_time.strftime('%Y%m%d-%H%M%S')}.mcap"

    if role == "perception":
        if no_zenoh:
            raise typer.BadParameter("--role perception talks over zenoh: drop --no-zenoh")
        emit_json(_perception(cfg, duration))
        return
    if excitation is not None and role != "all":
        raise typer.BadParameter("--mission excitation runs in one process: --role all")
    if role == "control" and (no_zenoh or mission != "wall-follow"):
        raise typer.BadParameter("--role control is the wall-follow mission over zenoh: "
                                 "use --mission wall-follow and keep zenoh on")
    if not emulated:  # on the vehicle: every device that runs needs its port, found before anything opens
        _check_ports(cfg)
    summary = _run(cfg, excitation or survey, mission, role, emulated=emulated, record=record, no_zenoh=no_zenoh,
                   controller=controller, duration=duration, lockstep=lockstep)
    out = {"record": str(record) if record else None, **{k: summary[k] for k in
                                                         ("ticks", "overruns", "driver_crashes")},
           "safety": summary["safety"]["level"], "recording": summary.get("recording")}
    if "realtime" in summary:   # real time: what the control loop's thread was granted
        out["realtime"] = summary["realtime"]
    if survey is not None:
        out["survey"] = survey.progress()
    emit_json(out)


def _with_excitation(cfg, excite: str, duration: Optional[float]):
    """(config with the excitation's navigation tuning, the mission, the run's duration)."""
    import dataclasses

    from onboard.missions.excitation import NAV_ACCEL_NOISE, ExcitationMission, default_plan
    from vehicle.model import VehicleModel

    axes = dof_list(excite, "--excite")
    excitation = ExcitationMission(segments=default_plan(VehicleModel(cfg.vehicle), axes), rest=4.0)
    # the station-keeping EKF tuning would gate out the DVL pings of a thrust reversal
    nav = dataclasses.replace(cfg.runtime.navigation, accel_noise=(NAV_ACCEL_NOISE,) * 3)
    cfg = dataclasses.replace(cfg, runtime=dataclasses.replace(cfg.runtime, navigation=nav))
    if duration is None:
        duration = excitation.total + 0.5
    typer.echo(f"excitation of {', '.join(axes)}: {excitation.total:.0f} s; navigation accel_noise "
               f"{NAV_ACCEL_NOISE:g} for the run", err=True)
    return cfg, excitation, duration


def _with_survey(cfg):
    """(config with the Micron set for the survey, the mission); a bad [survey] table exits 2."""
    from onboard.missions.wall_survey import WallSurveyMission, load_survey_config, with_survey_sonar

    try:
        survey = load_survey_config(cfg)
    except ConfigError as err:
        fail(str(err))
    return with_survey_sonar(cfg, survey), WallSurveyMission(survey, sonar_mount=cfg.vehicle.sensors.sonar)


def _with_tank(cfg, tank: Optional[Path]):
    """The config with the environment of ``tank`` (the plant's tank, current, start pose)."""
    if tank is None:
        return cfg
    import dataclasses

    from vehicle.params import load_environment
    return dataclasses.replace(cfg, environment=load_environment(cfg_path(tank)))


def _with_overrides(cfg, listen: Optional[list[str]], connect: Optional[list[str]], vehicle_id: Optional[str],
                    mode: Optional[str] = None, role: str = "all", rt_priority: Optional[int] = None):
    """The config with the command line's zenoh mode, endpoints, vehicle id and real-time
    priority. A daemon that
    connects (to a router) keeps listening; only ``--role perception``, a second process beside
    the control daemon, drops the config's listen endpoint (it would be the daemon's own)."""
    import dataclasses

    z = cfg.runtime.zenoh
    if mode == "client" and listen:
        raise typer.BadParameter("--listen: a zenoh client does not listen (use --mode peer)")
    if mode:
        z = dataclasses.replace(z, mode=mode)
    if listen:
        z = dataclasses.replace(z, listen=tuple(listen))
    if connect:
        keep = listen or role != "perception"
        z = dataclasses.replace(z, connect=tuple(connect), listen=z.listen if keep else ())
    veh = cfg.vehicle
    if vehicle_id:
        veh = dataclasses.replace(veh, vehicle=dataclasses.replace(veh.vehicle, id=vehicle_id))
    sec = cfg.runtime.runtime
    if rt_priority is not None:
        sec = dataclasses.replace(sec, realtime=dataclasses.replace(sec.realtime, priority=rt_priority))
    return dataclasses.replace(cfg, runtime=dataclasses.replace(cfg.runtime, zenoh=z, runtime=sec), vehicle=veh)


def _check_ports(cfg) -> None:
    from onboard.runtime.devices import check_ports
    try:
        check_ports(cfg, {})
    except ValueError as err:
        for line in str(err).splitlines():
            typer.echo(f"auv: error: {line}", err=True)
        raise typer.Exit(2)


def _perception(cfg, duration: Optional[float]) -> dict:
    from common.clock import run as run_clock
    from onboard.runtime.roles import run_perception

    async def perception(clock):
        return await run_perception(cfg, clock, duration)
    return run_clock(perception, lockstep=False)


def _run(cfg, preset, mission: str, role: str, *, emulated: bool, record, no_zenoh: bool,
         controller: Optional[str], duration: Optional[float], lockstep: bool) -> dict:
    from common.clock import run as run_clock
    from onboard.runtime.daemon import Daemon
    from scenarios.emulated import EmulatedVehicle

    async def main(clock):
        mis, comps = preset, []   # the excitation or the survey, built beforehand
        if mission == "wall-survey":
            comps.append(mis.component())
        if mission == "wall-follow":
            from onboard.missions.wallfollow import WallFollowMission, mission_component
            mis = WallFollowMission.from_config(cfg, remote=(role == "control"))
            comps.append(mission_component(mis))
            if role == "all":
                from onboard.perception.node import PerceptionNode
                comps.insert(0, PerceptionNode(cfg))
        kw = dict(record=record, zenoh=not no_zenoh, mission=mis,
                  controller=controller or {"wall-follow": "position", "wall-survey": "cascade"}.get(mission))
        if emulated:
            v = EmulatedVehicle(cfg, clock, **kw)
            return await v.run(duration=duration, install_signals=True, components=tuple(comps))
        d = Daemon(cfg, clock, **kw)
        d.components.extend(comps)
        return await d.run(duration=duration, install_signals=True)

    return run_clock(main, lockstep=lockstep)
