"""What the command modules share: option declarations, value parsers, config lookup, output.

Every numeric option goes through :func:`number` (finite, in a documented range, one-line
error, exit 2); comma-separated lists through :func:`floats`, :func:`dof_list` and
:func:`axes`. Every JSON line goes through :func:`emit_json` (``common.jsonenc.dumps``: never
NaN or Infinity). A user error raises ``typer.BadParameter`` or calls :func:`fail`; ``cli.app``
turns both into ``auv: error: ...`` (exit 2; a runtime failure exits 1).
"""

from __future__ import annotations

import logging
import math
import re
from pathlib import Path
from typing import Any, Callable, NoReturn, Optional

import typer

from common.jsonenc import dumps

DEFAULT_VEHICLE = Path("config/girona500.toml")
DEFAULT_TANK = Path("config/tank.toml")
DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
DOFS4 = ("surge", "sway", "heave", "yaw")
SEED_MAX = 2**32 - 1
EXTRA_ARGS = {"allow_extra_args": True, "ignore_unknown_options": True}


# zenoh's errors end each clause with the Rust source location (" at /root/.cargo/...rs:61."):
# noise for an operator
_RUST_LOCATION = re.compile(r"\s+at /\S+?\.rs:\d+\.?")


def one_line(msg: Any) -> str:
    """An error message as one line: its first line, without zenoh's Rust source locations."""
    text = _RUST_LOCATION.sub("", str(msg)).replace("ZError: ", "zenoh: ")
    return " ".join(text.strip().splitlines()[:1]) or "failed"


def fail(msg: str, code: int = 2) -> NoReturn:
    """One line on stderr, then exit: 2 for a user error, 1 for a runtime failure."""
    typer.echo(f"auv: error: {one_line(msg)}", err=True)
    raise typer.Exit(code)


def emit_json(obj: Any, *, indent: int | None = None, err: bool = False) -> None:
    """Print ``obj`` as one strict JSON document (a line unless ``indent``)."""
    typer.echo(dumps(obj, indent=indent), err=err)


# --------------------------------------------------------------------------- numbers


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e10 else f"{x:g}"


def _bounds(lo: float | None, hi: float | None, lo_open: bool, hi_open: bool, unit: str) -> str:
    left = "(" if lo_open or lo is None else "["
    right = ")" if hi_open or hi is None else "]"
    a = "-inf" if lo is None else _num(lo)
    b = "inf" if hi is None else _num(hi)
    return f"{left}{a}, {b}{right}" + (f" {unit}" if unit else "")


def check_range(name: str, v: float, lo: float | None = None, hi: float | None = None, *,
                lo_open: bool = False, hi_open: bool = False, unit: str = "") -> float:
    """``v`` if finite and within the bounds, else ``typer.BadParameter`` naming all three."""
    pre = f"{name}: " if name else ""
    if not math.isfinite(v):
        raise typer.BadParameter(f"{pre}{v} is not a finite number")
    below = lo is not None and (v <= lo if lo_open else v < lo)
    above = hi is not None and (v >= hi if hi_open else v > hi)
    if below or above:
        raise typer.BadParameter(f"{pre}{_num(v)} is outside {_bounds(lo, hi, lo_open, hi_open, unit)}")
    return v


def number(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False, hi_open: bool = False,
           unit: str = "", integer: bool = False) -> Callable[[str], float | int]:
    """A typer ``parser=``: the text as a finite float (or an int) within the bounds."""
    def parse(text: Any) -> float | int:
        if isinstance(text, (int, float)) and not isinstance(text, bool):
            v = text                                  # a default value, already a number
        else:
            try:
                v = int(text, 0) if integer else float(text)
            except (TypeError, ValueError):
                kind = "an integer" if integer else "a number"
                raise typer.BadParameter(f"{text!r} is not {kind}") from None
        check_range("", float(v), lo, hi, lo_open=lo_open, hi_open=hi_open, unit=unit)
        return int(v) if integer else float(v)
    return parse


def range_help(text: str, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
               hi_open: bool = False, unit: str = "") -> str:
    """``text`` followed by the documented range, for ``--help``."""
    return f"{text} {_bounds(lo, hi, lo_open, hi_open, unit)}"


def num_option(default: Any, *names: str, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, hi_open: bool = False, unit: str = "", integer: bool = False,
               help: str = "", **kw: Any) -> Any:
    """A numeric ``typer.Option`` whose help ends with its range and whose parser enforces it."""
    bounds = dict(lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, unit=unit)
    return typer.Option(default, *names, parser=number(**bounds, integer=integer),
                        metavar="INT" if integer else "NUM", help=range_help(help, **bounds), **kw)


def field_option(cls: type, name: str, *flags: str, help: str = "") -> Any:
    """A numeric option with the default, range and unit of the config field ``cls.name`` (its
    ``common.tomlconf.q`` metadata): the command line refuses what the config loader would."""
    import dataclasses

    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    m = f.metadata
    return num_option(f.default, *(flags or (f"--{name.replace('_', '-')}",)), lo=m.get("min"), hi=m.get("max"),
                      lo_open=bool(m.get("min_open")), hi_open=bool(m.get("max_open")),
                      unit=m.get("unit") or "", integer=f.type in (int, "int"), help=help or m.get("doc", ""))


def seed_option(help: str = "random seed", default: Optional[int] = None) -> Any:
    return num_option(default, "--seed", lo=0, hi=SEED_MAX, integer=True, help=help)


def rt_priority_option(help: str) -> Any:
    """``--rt-priority``: SCHED_FIFO for the event loop's thread (common.realtime)."""
    return num_option(None, "--rt-priority", lo=0, hi=99, integer=True, help=help)


def timeout_option(help: str = "seconds to wait for the acknowledgement") -> Any:
    return num_option(3.0, "--timeout", lo=0, hi=600, lo_open=True, unit="s", help=help)


# --------------------------------------------------------------------------- lists


def floats(text: Optional[str], n: int, name: str, lo: float | None = None, hi: float | None = None,
           unit: str = "") -> Optional[list[float]]:
    """``"a,b,c"`` -> n finite floats, each within [lo, hi] when given."""
    if text is None:
        return None
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise typer.BadParameter(f"{name}: expected {n} comma-separated numbers, got {text!r}") from None
    if len(vals) != n:
        raise typer.BadParameter(f"{name}: expected {n} values, got {len(vals)}")
    for i, v in enumerate(vals):
        if not math.isfinite(v):
            raise typer.BadParameter(f"{name}: value {i + 1} ({v}) is not a finite number")
        if lo is not None and not lo <= v <= hi:
            raise typer.BadParameter(f"{name}: {v} is outside [{lo}, {hi}]" + (f" {unit}" if unit else ""))
    return vals


def dof_list(text: str, option: str) -> tuple[str, ...]:
    """``"surge,yaw"`` -> ("surge", "yaw"): a non-empty subset of the four controlled DoFs."""
    out = tuple(d.strip().lower() for d in text.split(",") if d.strip())
    if not out or any(d not in DOFS4 for d in out):
        raise typer.BadParameter(f"{option}: a comma-separated subset of surge, sway, heave, yaw")
    return out


def axes(text: str, option: str, limits: dict[str, tuple[float, str]]) -> dict[str, float]:
    """``"surge=0.1,yaw=0.2"`` -> {"surge": 0.1, "yaw": 0.2}; every axis known, once, its value
    finite and within ``+-limits[axis][0]`` (unit ``limits[axis][1]``)."""
    out: dict[str, float] = {}
    for item in (p.strip() for p in text.split(",")):
        name, sep, val = item.partition("=")
        name = name.strip().lower()
        if not sep or name not in limits:
            raise typer.BadParameter(f"{option}: expected axis=value pairs with axes from "
                                     f"{', '.join(limits)}, got {item!r}")
        if name in out:
            raise typer.BadParameter(f"{option}: {name} given twice")
        try:
            v = float(val)
        except ValueError:
            raise typer.BadParameter(f"{option}: {name}={val!r} is not a number") from None
        lim, unit = limits[name]
        out[name] = check_range(f"{option} {name}", v, -lim, lim, unit=unit)
    return out


# --------------------------------------------------------------------------- zenoh endpoints


ZENOH_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream")


def endpoint(text: Any) -> str:
    """A typer ``parser=``: a zenoh endpoint ``<protocol>/<host>:<port>`` (``unixsock-stream/<path>``),
    the protocol one of :data:`ZENOH_PROTOCOLS` and the port in [0, 65535] (0: any, to listen)."""
    text = str(text)
    proto, sep, addr = text.partition("/")
    addr = addr.split("?", 1)[0].split("#", 1)[0]
    if not sep or proto.lower() not in ZENOH_PROTOCOLS or not addr:
        raise typer.BadParameter(f"{text!r} is not a zenoh endpoint: expected <protocol>/<host>:<port> "
                                 f"with a protocol from {', '.join(ZENOH_PROTOCOLS)}")
    if proto.lower() != "unixsock-stream":
        host, colon, port = addr.rpartition(":")
        if not colon or not host or not port.isdigit() or int(port) > 65535:
            raise typer.BadParameter(f"{text!r}: expected {proto}/<host>:<port> with a port in [0, 65535]")
    return text


def endpoint_option(default: Any, *names: str, help: str = "") -> Any:
    """A zenoh endpoint option (``--connect``, ``--listen``), checked by :func:`endpoint`."""
    return typer.Option(default, *names, parser=endpoint, metavar="ENDPOINT", help=help)


# --------------------------------------------------------------------------- config files


def config_search(name: str = "girona500.toml") -> list[Path]:
    """Where a config named ``name`` is looked for when no ``--config`` is given, in order:
    ``$AUV_CONFIG`` (a file), ``$XDG_CONFIG_HOME/auv-onboard/`` (default ``~/.config``),
    ``/etc/auv-onboard/``, then the packaged defaults (``vehicle.params.CONFIG_DIR``)."""
    import os

    from vehicle.params import CONFIG_DIR

    out = [Path(os.environ["AUV_CONFIG"])] if os.environ.get("AUV_CONFIG") else []
    xdg = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return out + [Path(xdg) / "auv-onboard" / name, Path("/etc/auv-onboard") / name, CONFIG_DIR / name]


def cfg_path(p: Optional[Path], name: str = "girona500.toml") -> Path:
    """A config path as given, else the file of that name in the packaged config directory;
    ``None`` (no ``--config``): the first of :func:`config_search` that exists."""
    from vehicle.params import CONFIG_DIR

    if p is None:
        found = [c for c in config_search(name) if c.exists()]
        return found[0] if found else CONFIG_DIR / name
    if p.exists() or p.is_absolute():
        return p
    alt = CONFIG_DIR / p.name
    return alt if alt.exists() else p


def require_file(p: Path) -> Path:
    if not p.exists():
        fail(f"{p}: no such file")
    return p


def require_recording(p: Path) -> Path:
    """``p`` if it is an MCAP file, else a one-line user error (exit 2). From then on a read of
    a recording that stops early (cut by a power loss) prints one warning line on stderr."""
    from common.mcapread import NotMcapError, check_mcap, on_truncated

    require_file(p)
    try:
        check_mcap(p)
    except NotMcapError as err:
        fail(str(err))
    except OSError as err:
        fail(f"{p}: {err.strerror or err}")
    on_truncated(_warn_truncated)
    return p


_warned: set[str] = set()


def _warn_truncated(status: Any) -> None:
    if status.path not in _warned:   # replay and verify read a file more than once
        _warned.add(status.path)
        typer.echo(f"auv: warning: {status.note()}", err=True)


# --------------------------------------------------------------------------- options


# --------------------------------------------------------------------------- the option vocabulary
# One meaning per name on every command (docs/cli.md): --config FILE the vehicle + runtime config
# (auv hil: the bridge config), --tank FILE the environment, --vehicle-id ID, --out FILE (always a
# file), --plot FILE (a PNG), --plot-dir DIR (a folder of figures). Older spellings stay one release
# as deprecated aliases: cli.app warns on stderr when one is used.

#: primary name -> its deprecated spellings (an option declaring both is an alias)
DEPRECATED = {"--config": ("--vehicle",), "--vehicle-id": ("--vehicle",), "--vehicle-config": ("--vehicle",),
              "--plot-dir": ("--out", "--plot")}


def _aliased(help: str, old: tuple[str, ...]) -> str:
    return help + (f" ({', '.join(old)}: deprecated)" if old else "")


CONFIG_LOOKUP = "default: $AUV_CONFIG, $XDG_CONFIG_HOME/auv-onboard/, /etc/auv-onboard/, then the packaged one"


def config_option(default: Any = None, help: str = "vehicle + runtime config",
                  old: tuple[str, ...] = ()) -> Any:
    """``--config FILE``; without it (``None``) :func:`cfg_path` looks the file up (:func:`config_search`)."""
    more = f" ({CONFIG_LOOKUP})" if default is None and "default" not in help else ""
    return typer.Option(default, "--config", *old, metavar="FILE", help=_aliased(help + more, old))


def tank_option(default: Any = DEFAULT_TANK, help: str = "environment config (tank walls, start pose)") -> Any:
    return typer.Option(default, "--tank", metavar="FILE", help=help)


def vehicle_id_option(default: Any, help: str = "vehicle id", old: tuple[str, ...] = ()) -> Any:
    return typer.Option(default, "--vehicle-id", *old, metavar="ID", help=_aliased(help, old))


def out_option(default: Any, help: str) -> Any:
    return typer.Option(default, "--out", metavar="FILE", help=help)


def plot_dir_option(default: Any, help: str, old: tuple[str, ...] = ()) -> Any:
    return typer.Option(default, "--plot-dir", *old, metavar="DIR", help=_aliased(help, old))


def deprecated_aliases(command: Any) -> dict[str, str]:
    """{old spelling: primary name} of a click command's options (see :data:`DEPRECATED`)."""
    out: dict[str, str] = {}
    for p in getattr(command, "params", ()):
        names = list(getattr(p, "opts", ())) + list(getattr(p, "secondary_opts", ()))
        if names and names[0] in DEPRECATED:
            out.update({n: names[0] for n in names[1:] if n in DEPRECATED[names[0]]})
    return out


# mTLS for every shore tool that opens zenoh (docs/security.md): add both to a command's
# parameters and pass them to shore.client.session(..., tls_dir=, identity=)
TLS_DIR = typer.Option(None, "--tls-dir", envvar="AUV_TLS_DIR", metavar="DIR",
                       help="connect with mTLS: directory with ca.pem and <identity>.pem/.key (tls/ endpoints)")
IDENTITY = typer.Option("shore", "--identity", envvar="AUV_IDENTITY", metavar="NAME",
                        help="with --tls-dir: the certificate to present (its CN), e.g. shore or viewer")


# --------------------------------------------------------------------------- logging


_log_level_given = False


class OneLineFormatter(logging.Formatter):
    """One line per record: newlines folded, an exception as its type and message (the full
    traceback only with ``--debug``)."""

    def __init__(self, debug: bool):
        super().__init__("%(asctime)s %(levelname)s %(name)s: %(message)s")
        self.debug = debug

    def format(self, record: logging.LogRecord) -> str:
        if self.debug:
            return super().format(record)
        msg = record.getMessage()
        if record.exc_info and record.exc_info[1] is not None:
            e = record.exc_info[1]
            msg += f" ({type(e).__name__}: {e})"
        line = f"{self.formatTime(record)} {record.levelname} {record.name}: {msg}"
        return " | ".join(line.splitlines())


def setup_logging(level: Optional[str], debug: bool) -> None:
    """Root logger to stderr, one line per record; WARNING unless ``--log-level`` says otherwise."""
    import sys

    global _log_level_given
    _log_level_given = level is not None
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(OneLineFormatter(debug))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel((level or "warning").upper())


def default_log_level(level: str) -> None:
    """A command's own default (``auv run``: info), unless ``--log-level`` was given."""
    if not _log_level_given:
        logging.getLogger().setLevel(level.upper())
