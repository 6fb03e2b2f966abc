"""The ``auv`` command line: the typer app, its global options and the exit-code contract.

Global options (before or after the command: ``auv --log-level info run`` = ``auv run
--log-level info``): ``--version``, ``-h/--help``, ``--debug`` (tracebacks), ``--log-level``.

Exit codes: 0 done; 2 user error (bad option, bad config, missing file), printed as one line
``auv: error: ...``; 1 runtime failure (the device or vehicle did not answer, a file could not
be written, an unexpected exception: one line, the traceback only with ``--debug``); 130 when
interrupted. Each command module imports its heavy parts lazily, so ``auv -h`` stays fast and
shore tools never load the runtime.
"""

from __future__ import annotations

import sys
import traceback
from typing import Any, Literal, Optional, Sequence

import typer

from cli import campaign, cmd, config, devices, foxglove, hil, log, run, scenario, shore, sim, tune
from cli.options import EXTRA_ARGS, deprecated_aliases, one_line, setup_logging
from common.tomlconf import ConfigError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  context_settings={"help_option_names": ["-h", "--help"]},
                  help="auv-onboard: Girona500 onboard runtime, simulator and HIL bridge. "
                       "--debug and --log-level may also follow the command.")

LogLevel = Literal["debug", "info", "warning", "error"]


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version
        try:
            v = version("auv-onboard")
        except PackageNotFoundError:  # run from a checkout that was never installed
            v = "unknown"
        typer.echo(f"auv-onboard {v}")
        raise typer.Exit(0)


@app.callback()
def _global(
    version: bool = typer.Option(False, "--version", is_eager=True, callback=_version,
                                 help="print the version and exit"),
    debug: bool = typer.Option(False, "--debug", help="show tracebacks and full log records"),
    log_level: Optional[LogLevel] = typer.Option(None, "--log-level", case_sensitive=False,
                                                 help="stderr log level (default: warning; auv run: info)"),
) -> None:
    setup_logging(log_level, debug)


app.command("sim")(sim.sim)
app.command("probe", context_settings=EXTRA_ARGS)(devices.probe)
app.command("emulate", context_settings=EXTRA_ARGS)(devices.emulate)
app.command("run")(run.run_daemon)
app.add_typer(scenario.app, name="scenario")
app.command("campaign")(campaign.campaign)
app.add_typer(log.app, name="log")
app.add_typer(config.app, name="config")
app.command("tune")(tune.tune)
for _name in ("monitor", "joystick", "fault", "replay", "plot", "verify", "identify"):
    app.command(_name)(getattr(shore, _name))
app.add_typer(cmd.app, name="cmd")
app.command("hil")(hil.hil_command)
app.command("foxglove")(foxglove.foxglove)


# --------------------------------------------------------------------------- entry point


def hoist_globals(args: Sequence[str]) -> list[str]:
    """Move ``--debug`` and ``--log-level X`` given after the command in front of it (up to a
    ``--``), where the app's callback reads them."""
    front: list[str] = []
    rest: list[str] = []
    i, args = 0, list(args)
    while i < len(args):
        a = args[i]
        if a == "--":
            rest += args[i:]
            break
        if a == "--debug" or a.startswith("--log-level="):
            front.append(a)
        elif a == "--log-level" and i + 1 < len(args):
            front += args[i:i + 2]
            i += 1
        else:
            rest.append(a)
        i += 1
    return front + rest


def _command_of(args: Sequence[str]) -> tuple[Any, str, list[str]]:
    """The click command ``args`` name (walking the groups), its path and the arguments after it."""
    from typer.core import TyperGroup

    cmd, path, rest = typer.main.get_command(app), "auv", list(args)
    while isinstance(cmd, TyperGroup):
        i = 0
        while i < len(rest) and rest[i].startswith("-"):   # the global options, in front (hoisted)
            i += 2 if rest[i] == "--log-level" else 1
        if i >= len(rest) or rest[i] not in cmd.commands:
            return None, path, []
        cmd, path, rest = cmd.commands[rest[i]], f"{path} {rest[i]}", rest[i + 1:]
    return cmd, path, rest


def warn_deprecated(args: Sequence[str]) -> list[str]:
    """One warning line on stderr for each deprecated option spelling in ``args``; returns them."""
    cmd, path, rest = _command_of(args)
    aliases = deprecated_aliases(cmd) if cmd is not None else {}
    used = []
    for a in rest[: rest.index("--")] if "--" in rest else rest:
        name = a.split("=", 1)[0]
        if name in aliases:
            used.append(name)
            sys.stderr.write(f"auv: warning: {name} is deprecated for {path}: use {aliases[name]}\n")
    return used


def _usage_message(e: Exception) -> str:
    msg = e.format_message() if hasattr(e, "format_message") else str(e)
    msg = " ".join(msg.replace("Value error, ", "").split())
    msg = msg.removeprefix("Invalid value: ")  # raised in a command body: the message names the option
    ctx = getattr(e, "ctx", None)
    return f"{msg} (see '{ctx.command_path} -h')" if ctx is not None else msg


# optional dependencies (pyproject extras) by top-level module: a command that needs one on an
# install without it says which extra to install
EXTRAS = {"matplotlib": "shore", "control": "shore", "scipy": "shore", "cryptography": "shore",
          "pygame": "gamepad", "dask": "campaign", "distributed": "campaign"}


def _error(msg: str, code: int, debug: bool) -> int:
    if debug:
        traceback.print_exc()
    sys.stderr.write(f"auv: error: {one_line(msg)}\n")
    return code


def run_app(argv: Sequence[str] | None = None) -> int:
    """Run the command line on ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    # typer 0.29 vendors click: its exception classes live here (typer.Abort is public)
    from typer._click.exceptions import ClickException, NoArgsIsHelpError, UsageError

    args = hoist_globals(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args[: args.index("--")] if "--" in args else "--debug" in args
    try:
        warn_deprecated(args)
        rc = app(args=args, prog_name="auv", standalone_mode=False)
    except NoArgsIsHelpError as e:   # the help was printed: a usage error, without a message
        return e.exit_code
    except UsageError as e:
        return _error(_usage_message(e), 2, False)
    except ClickException as e:
        return _error(e.format_message(), e.exit_code, debug)
    except ConfigError as e:
        return _error(str(e), 2, debug)
    except ModuleNotFoundError as e:
        extra = EXTRAS.get((e.name or "").split(".")[0])
        if extra is None:
            return _error(f"{type(e).__name__}: {e}", 1, debug)
        return _error(f"{e.name} is not installed (an optional dependency): pip install 'auv-onboard[{extra}]'",
                      1, debug)
    except (KeyboardInterrupt, typer.Abort):
        sys.stderr.write("auv: interrupted\n")
        return 130
    except Exception as e:  # a runtime failure: one line, the traceback with --debug
        return _error(f"{type(e).__name__}: {e}", 1, debug)
    return rc if isinstance(rc, int) else 0


def main() -> None:
    sys.exit(run_app())
