"""The daemon's configuration: the runtime sections of the vehicle file.

``config/girona500.toml`` holds the vehicle model (``vehicle.params``) and, in the tables named
by ``vehicle.params.RUNTIME_SECTIONS``, how the vehicle runs: which devices are hardware
(a port string) or emulated, navigation, control, safety, zenoh and recording. Everything is
validated as strictly as the vehicle model: unknown keys are errors.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from common.realtime import RealtimeConfig
from common.tomlconf import ConfigError, from_dict, load, q, read_toml
from onboard.link.bus import ZenohConfig
from onboard.gnc.navigation import NavConfig
from onboard.gnc.safety import SafetyConfig
from messages.faults import FaultsConfig
from vehicle.params import RUNTIME_SECTIONS, Environment, Vehicle, load_environment

BACKENDS = ("emulated", "hardware", "off")
DEVICE_NAMES = ("micron", "dvl", "ahrs", "depth", "thrusters")


@dataclass(frozen=True, kw_only=True)
class DeviceEntry:
    backend: str = q("emulated", choices=BACKENDS)
    port: str = q("", doc="hardware: the port string (/dev/ttyUSB0, socket://..., socketcan:can0)")
    driver: dict = q({}, doc="driver options (see the device's driver config)")
    emulator: dict = q({}, doc="emulator options: noise, bias, dropout, faults")

    def __post_init__(self) -> None:
        if self.backend == "hardware" and not self.port:
            raise ValueError("a hardware device needs a port")


@dataclass(frozen=True, kw_only=True)
class Devices:
    micron: DeviceEntry = q(DeviceEntry())
    dvl: DeviceEntry = q(DeviceEntry())
    ahrs: DeviceEntry = q(DeviceEntry())
    depth: DeviceEntry = q(DeviceEntry())
    thrusters: DeviceEntry = q(DeviceEntry())

    def items(self):
        return [(n, getattr(self, n)) for n in DEVICE_NAMES]


@dataclass(frozen=True, kw_only=True)
class RuntimeSection:
    environment: str = q("tank.toml", doc="environment file for emulation, relative to this file")
    control_rate: float = q(20.0, unit="Hz", min=1.0, max=500.0)
    controller: str = q("cascade", choices=("velocity", "cascade", "position"))
    request_ttl_periods: float = q(3.0, min=1.0, max=100.0, doc="request expiry, in control periods")
    health_rate: float = q(1.0, unit="Hz", min=0.1, max=50.0)
    truth_rate: float = q(20.0, unit="Hz", min=0.0, max=1000.0, doc="emulated: sim/truth publish rate (0 = off)")
    seed: int = q(0, min=0, max=2**63 - 1)
    align_to_dvl: bool = q(True, doc="real time: shift the control tick's phase so that a tick comes about 2 ms "
                                     "after each DVL ensemble (its new velocity is used at once); lockstep runs "
                                     "keep a fixed phase")
    realtime: RealtimeConfig = q(RealtimeConfig(), doc="real time: the control loop thread's scheduling and a "
                                                     "CPU wake-up latency request (common.realtime; docs/hil.md, "
                                                     "Timing)")


@dataclass(frozen=True, kw_only=True)
class Recording:
    enabled: bool = q(True)
    directory: str = q("runs")
    raw_bytes: bool = q(False, doc="also record raw device bytes (tap)")
    chunk_size: int = q(65536, min=4096, max=1 << 26)
    flush_interval: float = q(0.8, unit="s", min=0.05, max=60.0, doc="bounds the loss on SIGKILL: flush interval + a tick <= 1 s")
    foxglove: bool = q(True, doc="also record the Foxglove scene: frames, poses, sonar returns, tank, "
                                 "lines, waypoints, logs (vehicle.scene)")


@dataclass(frozen=True, kw_only=True)
class Runtime:
    runtime: RuntimeSection = q(RuntimeSection())
    devices: Devices = q(Devices())
    navigation: NavConfig = q(NavConfig())
    control: dict = q({}, doc="controller gains and limits (onboard.gnc.control)")
    safety: SafetyConfig = q(SafetyConfig())
    zenoh: ZenohConfig = q(ZenohConfig())
    recording: Recording = q(Recording())
    guidance: dict = q({})
    perception: dict = q({})
    survey: dict = q({}, doc="the wall survey (onboard.missions.wall_survey.SurveyConfig)")
    faults: FaultsConfig = q(FaultsConfig(), doc="emulated devices: faults at scheduled times")


@dataclass(frozen=True)
class DaemonConfig:
    path: Path
    vehicle: Vehicle
    runtime: Runtime
    environment: Environment


def load_config(path: str | Path) -> DaemonConfig:
    path = Path(path)
    data = read_toml(path)
    vehicle = load(Vehicle, path, ignore=RUNTIME_SECTIONS)
    runtime = from_dict(Runtime, {k: v for k, v in data.items() if k in RUNTIME_SECTIONS}, path)
    env_path = Path(runtime.runtime.environment)
    if not env_path.is_absolute():
        env_path = path.parent / env_path
    if not env_path.exists():
        raise ConfigError(path, "runtime.environment", f"no such file: {env_path}")
    return DaemonConfig(path, vehicle, runtime, load_environment(env_path))
