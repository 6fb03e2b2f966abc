"""The bridge's configuration (``config/hil.toml``): which device is served how, its zenoh
endpoint, the truth rate, the seed, faults, and what ``--write-config`` gives the daemon.

Strict like every config here (:mod:`common.tomlconf`): an unknown key, a wrong type, a serve
spec a device cannot use or a zenoh endpoint that clashes with the daemon's is a
:class:`ConfigError` naming the file, the key and what is allowed. The plant itself (rigid body,
thrusters, sensor mounts, the emulators' ``[devices.<name>.emulator]`` options) comes from the
vehicle file the bridge names, so ``auv run --emulated`` and ``auv hil`` fly the same vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from common.realtime import RealtimeConfig
from common.tomlconf import ConfigError, from_dict, q, read_toml
from drivers.registry import DEVICE_NAMES, DRIVERS
from messages.faults import FaultsConfig
from onboard.link.bus import ZenohConfig
from vehicle.params import Environment, Vehicle, load_environment, load_vehicle
from world.serve import ServeSpecError, parse_spec

DEFAULT_PATH = Path(__file__).resolve().parent.parent / "config" / "hil.toml"
BRIDGE_LISTEN = "tcp/127.0.0.1:7448"
DAEMON_LISTEN = "tcp/127.0.0.1:7447"
IN_PROCESS = ("mem", "virtual")        # specs that only exist inside one process


@dataclass(frozen=True, kw_only=True)
class DeviceServe:
    serve: str = q("pty", doc="pty | tcp:[HOST:]PORT | serial:PATH[?baud=N] (thrusters: socketcand:[HOST:]PORT | "
                              "socketcan:IFACE) | off")
    port: str = q("", doc="--write-config: the port the vehicle computer opens (default: derived from serve; "
                          "needed for serial:, the other end of the cable)")
    emulator: dict = q({}, doc="emulator options over the vehicle file's [devices.<name>.emulator]")


_CAN_DEFAULT = DeviceServe(serve="socketcand:127.0.0.1:29536")  # socketcand's own default port


@dataclass(frozen=True, kw_only=True)
class ServedDevices:
    micron: DeviceServe = q(DeviceServe())
    dvl: DeviceServe = q(DeviceServe())
    ahrs: DeviceServe = q(DeviceServe())
    depth: DeviceServe = q(DeviceServe())
    thrusters: DeviceServe = q(_CAN_DEFAULT)

    def __post_init__(self) -> None:
        for name, d in self.items():
            if d.serve == "off":
                continue
            can = DRIVERS[name].medium == "can"
            try:
                kind, _ = parse_spec(d.serve, can=can)
            except ServeSpecError as e:
                raise ValueError(f"{name}.serve: {e}") from None
            if kind in IN_PROCESS:
                raise ValueError(f"{name}.serve: {d.serve!r} exists only inside one process; the bridge serves "
                                 f"other processes and machines")

    def items(self) -> list[tuple[str, DeviceServe]]:
        return [(n, getattr(self, n)) for n in DEVICE_NAMES]


@dataclass(frozen=True, kw_only=True)
class BridgeSection:
    vehicle: str = q("girona500.toml", doc="vehicle file (plant, sensor mounts, emulator options), relative to this file")
    environment: str = q("", doc="environment file, relative to this file; default: the vehicle file's "
                                 "runtime.environment (tank.toml)")
    truth_rate: float = q(20.0, unit="Hz", min=1.0, max=1000.0, doc="sim/truth publish and record rate")
    esc_rate: float = q(10.0, unit="Hz", min=0.0, max=200.0, doc="sim/esc publish rate (0 = off)")
    timing_rate: float = q(1.0, unit="Hz", min=0.0, max=50.0,
                           doc="sim/timing publish rate: sensor output timing (0 = off)")
    seed: int = q(0, min=0, max=2**63 - 1, doc="random seed of the plant and the sensor noise")
    hold_until_commanded: bool = q(True, doc="the vehicle stays at its start pose, at rest, until the ESC bank "
                                             "receives its first RawCommand (the vehicle computer is up)")
    link_dir: str = q("runs/hil", doc="stable symlinks DIR/<device> -> the pty of each pty-served device "
                                      "(relative to the working directory; \"\" = none)")
    record_directory: str = q("runs", doc="default MCAP directory (hil-<time>.mcap)")
    realtime: RealtimeConfig = q(RealtimeConfig(), doc="the bridge's event loop thread's scheduling and a CPU "
                                                     "wake-up latency request (common.realtime)")


@dataclass(frozen=True, kw_only=True)
class BridgeZenoh:
    """The bridge's own zenoh session: peer, scouting always off, its own listen endpoint."""
    listen: tuple[str, ...] = q((BRIDGE_LISTEN,), length=(1, 16))
    connect: tuple[str, ...] = q((), length=(0, 16))
    command_max_age: float = q(10.0, unit="s", min=0.0, max=86400.0,
                               doc="cmd/fault: refuse a time stamp further than this from the bridge's clock")
    extra_json5: str = q("", doc="extra JSON5 merged into the config (TLS, ACL: see docs/security.md)")

    def session_config(self) -> ZenohConfig:
        return ZenohConfig(mode="peer", listen=self.listen, connect=self.connect, multicast_scouting=False,
                           gossip_scouting=False, extra_json5=self.extra_json5,
                           command_max_age=self.command_max_age)


@dataclass(frozen=True, kw_only=True)
class DaemonSection:
    listen: str = q(DAEMON_LISTEN, doc="--write-config: the daemon's zenoh listen endpoint")


@dataclass(frozen=True, kw_only=True)
class BridgeConfig:
    bridge: BridgeSection = q(BridgeSection())
    devices: ServedDevices = q(ServedDevices())
    zenoh: BridgeZenoh = q(BridgeZenoh())
    daemon: DaemonSection = q(DaemonSection())
    faults: FaultsConfig = q(FaultsConfig(), doc="faults injected into the bridge's emulators at scheduled times")

    def __post_init__(self) -> None:
        for ep in self.zenoh.listen:
            if endpoints_clash(ep, self.daemon.listen):
                raise ValueError(f"zenoh.listen {ep!r} clashes with daemon.listen {self.daemon.listen!r}: the bridge "
                                 f"and the daemon each need their own endpoint")
        served = {n for n, d in self.devices.items() if d.serve != "off"}
        bad = sorted({f.device for f in self.faults.schedule} - served)
        if bad:
            raise ValueError(f"faults scheduled for devices the bridge does not serve: {', '.join(bad)}")


def endpoints_clash(a: str, b: str) -> bool:
    """Two listen endpoints that cannot both be bound: the same port on the same (or a wildcard) host."""
    def split(ep: str) -> tuple[str, str, str]:
        proto, _, addr = ep.partition("/")
        host, _, port = addr.rpartition(":")
        return proto, host.strip("[]"), port
    pa, ha, qa = split(a)
    pb, hb, qb = split(b)
    if qa != qb or qa in ("", "0") or ({pa, pb} - {"tcp", "tls"} and pa != pb):
        return False
    wild = ("0.0.0.0", "::", "")
    return ha == hb or ha in wild or hb in wild


@dataclass(frozen=True)
class Loaded:
    """The bridge config with its files resolved and loaded."""
    path: Path | None
    config: BridgeConfig
    vehicle_path: Path
    vehicle: Vehicle
    environment_path: Path
    environment: Environment
    vehicle_data: dict        # the vehicle file as parsed (the daemon config is written from it)

    def emulators(self) -> dict[str, dict]:
        """{device: emulator options} of the served devices: the vehicle file's table, then ours."""
        devs = self.vehicle_data.get("devices", {})
        out = {}
        for name, d in self.config.devices.items():
            if d.serve != "off":
                out[name] = {**(devs.get(name, {}).get("emulator", {}) or {}), **d.emulator}
        return out

    def serve(self) -> dict[str, str]:
        return {n: d.serve for n, d in self.config.devices.items() if d.serve != "off"}


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _resolve(base: Path, name: str) -> Path:
    p = Path(name)
    return p if p.is_absolute() else base / p


def load_bridge_config(path: str | Path | None = None, *, vehicle: str | Path | None = None,
                       overrides: dict | None = None) -> Loaded:
    """Load the bridge config (``None``: the defaults, files resolved against ``config/``),
    apply ``overrides`` ({section: {key: value}}, from the command line, validated the same way)
    and load the vehicle and environment files it names."""
    p = Path(path) if path is not None else None
    data = read_toml(p) if p is not None else {}
    data = _merge(data, overrides or {})
    where = p if p is not None else "<defaults>"
    cfg = from_dict(BridgeConfig, data, where)
    base = p.parent if p is not None else DEFAULT_PATH.parent
    vpath = Path(vehicle) if vehicle is not None else _resolve(base, cfg.bridge.vehicle)
    veh = load_vehicle(vpath)
    vdata = read_toml(vpath)
    env_name = cfg.bridge.environment
    env_base = base
    if not env_name:  # the same environment the daemon would load from this vehicle file
        env_name = vdata.get("runtime", {}).get("environment", "tank.toml")
        env_base = vpath.parent
    epath = _resolve(env_base, env_name)
    if not epath.exists():
        raise ConfigError(where, "bridge.environment", f"no such file: {epath}")
    env = load_environment(epath)
    return Loaded(p, cfg, vpath.resolve(), veh, epath.resolve(), env, vdata)
