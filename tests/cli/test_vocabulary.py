"""One option vocabulary (docs/cli.md), checked on every command registered in ``cli.app`` (the
ones added later included): each option name is in the table below or a declared deprecated
alias, names that mean a file or a folder say so, choices are case-insensitive and listed in the
help, ``-h`` and ``--help`` work everywhere, and the deprecated spellings warn on stderr."""

from __future__ import annotations

import re

import pytest
import typer
from typer.core import TyperArgument, TyperGroup, TyperOption

from cli.app import app, warn_deprecated
from cli.options import DEPRECATED, deprecated_aliases
from tests.cli.helpers import auv

#: every option name a command may declare, with the metavar it must show (None: any, or a flag).
#: A new option name is a decision: add it here (and to docs/cli.md) rather than invent a synonym.
VOCABULARY: dict[str, str | None] = {
    # files and folders: one meaning each
    "--config": "FILE", "--tank": "FILE", "--vehicle-config": "FILE", "--out": "FILE", "--plot": "FILE",
    "--plant": "FILE", "--write-config": "FILE", "--plot-dir": "DIR", "--link-dir": "DIR", "--out-dir": "DIR", "--tls-dir": "DIR",
    # identities and endpoints
    "--vehicle-id": "ID", "--identity": "NAME", "--connect": "ENDPOINT", "--listen": "ENDPOINT",
    "--daemon-listen": "ENDPOINT", "--mode": None, "--host": "ADDRESS", "--port": None,
    # output and behaviour
    "--json": None, "--force": None, "--once": None, "--lockstep": None, "--emulated": None, "--no-record": None,
    "--no-zenoh": None, "--zenoh": None, "--pty": None, "--loop": None, "--apply": None, "--stop": None,
    "--resume": None, "--gamepad": None, "--fit-gain": None,
    # numbers (NUM / INT with their range in the help)
    "--duration": None, "--seed": None, "--timeout": None, "--count": None, "--rate": None, "--wait": None,
    "--window": None, "--interval": None, "--speed": None, "--wait-subscriber": None, "--tcp": None,
    "--yaw-rate": None, "--surge": None, "--amplitude": None, "--amplitude-deg": None, "--hold": None, "--nav-filter-hz": None,
    "--ttl": None, "--prob": None, "--magnitude": None, "--index": None, "--overshoot-pp": None,
    "--settling-rel": None, "--truth-rate": None, "--rt-priority": None, "--max-surge": None, "--max-sway": None, "--max-heave": None,
    "--max-yaw": None, "--runs": None, "--jobs": None, "--param-error": None, "--added-mass": None,
    "--damping": None, "--buoyancy": None, "--current": None, "--noise": None, "--start-position": None,
    "--start-yaw-deg": None, "--seeds": "SEED,...", "--scheduler": "URL", "--figures": None, "--progress": None,
    # choices and lists
    "--controller": None, "--role": None, "--mission": None, "--excite": None, "--motion": None,
    "--source": None, "--select": None, "--dofs": None, "--dof": None, "--kind": None, "--axes": None,
    "--setpoints": None, "--wrench": None, "--serve": None,
    # global
    "--help": None, "--version": None, "--debug": None, "--log-level": None,
}
TYPE_PLACEHOLDER = re.compile(r"<(str|path|int|float|list\[[^>]*\]|text|string)>")


def _commands(cmd=None, path=("auv",)):
    cmd = cmd or typer.main.get_command(app)
    yield path, cmd
    if isinstance(cmd, TyperGroup):
        for name, sub in cmd.commands.items():
            yield from _commands(sub, (*path, name))


COMMANDS = [(" ".join(p), c) for p, c in _commands()]
LEAVES = [(p, c) for p, c in COMMANDS if not isinstance(c, TyperGroup)]


def _options(cmd):
    return [p for p in cmd.params if isinstance(p, TyperOption)]


def test_every_command_is_walked():
    names = {p for p, _ in LEAVES}
    for must in ("auv run", "auv sim", "auv probe", "auv verify", "auv log recover", "auv config show",
                 "auv scenario step", "auv cmd setpoint", "auv hil"):
        assert must in names
    assert len(LEAVES) >= 20


@pytest.mark.parametrize("path, cmd", LEAVES, ids=[p for p, _ in LEAVES])
def test_option_names_are_the_vocabulary(path, cmd):
    aliases = deprecated_aliases(cmd)
    for opt in _options(cmd):
        primary, *others = list(opt.opts) + list(opt.secondary_opts)
        assert primary in VOCABULARY, f"{path}: {primary} is not in the vocabulary (tests/cli/test_vocabulary.py)"
        for other in others:
            assert other.startswith("-") and (other in aliases or len(other) == 2 or other.startswith("--no-")), \
                f"{path}: {other} (for {primary}) is neither a short name nor a deprecated alias"
        want = VOCABULARY[primary]
        if want is not None:
            assert opt.metavar == want, f"{path}: {primary} shows {opt.metavar!r}, not {want}"
    names = {n for o in _options(cmd) for n in o.opts}
    assert "--vehicle" not in {o.opts[0] for o in _options(cmd)}, f"{path}: --vehicle is only a deprecated alias"
    if "--vehicle" in names:
        assert "--vehicle" in aliases


@pytest.mark.parametrize("path, cmd", LEAVES, ids=[p for p, _ in LEAVES])
def test_choices_are_case_insensitive(path, cmd):
    for p in cmd.params:
        if isinstance(p, (TyperOption, TyperArgument)) and p.type_descriptor.choices:
            assert not p.type_descriptor.case_sensitive, f"{path}: {p.name} choices are case-sensitive"


@pytest.mark.parametrize("path, cmd", COMMANDS, ids=[p for p, _ in COMMANDS])
def test_help_runs_lists_the_choices_and_shows_no_bare_type(path, cmd):
    args = path.split()[1:]
    r = auv(*args, "--help", columns=400)   # wide enough that no choice list wraps
    assert r.returncode == 0 and f"Usage: {path}" in r.stdout, r.stderr
    assert auv(*args, "-h", columns=400).stdout == r.stdout
    if isinstance(cmd, TyperGroup):
        return
    options = r.stdout.split("Options", 1)[-1]
    assert not TYPE_PLACEHOLDER.search(options), f"{path}: {TYPE_PLACEHOLDER.search(options).group()} in --help"
    for p in cmd.params:
        ch = p.type_descriptor.choices if isinstance(p, (TyperOption, TyperArgument)) else None
        for c in ch or ():
            assert re.search(rf"[<|{{]{re.escape(str(c))}[|>}}]", r.stdout), f"{path}: {p.name} choice {c} not listed"


def test_version():
    from importlib.metadata import version

    r = auv("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"auv-onboard {version('auv-onboard')}"


def test_deprecated_aliases_are_declared_with_their_new_name():
    for new, olds in DEPRECATED.items():
        assert new in VOCABULARY and all(o not in VOCABULARY for o in olds if o != "--out" and o != "--plot")


@pytest.mark.parametrize("args, old, new", [
    (["config", "show", "--json", "--vehicle", "config/girona500.toml"], "--vehicle", "--config"),
    (["--debug", "monitor", "--vehicle=g500", "--once"], "--vehicle", "--vehicle-id"),
    (["plot", "x.mcap", "--out", "figs"], "--out", "--plot-dir"),
    (["scenario", "wall-follow", "--plot", "runs"], "--plot", "--plot-dir"),
    (["hil", "--vehicle", "v.toml"], "--vehicle", "--vehicle-config"),
])
def test_deprecated_spelling_warns(capsys, args, old, new):
    assert warn_deprecated(args) == [old]
    err = capsys.readouterr().err
    assert err.startswith(f"auv: warning: {old} is deprecated for auv ") and err.rstrip().endswith(f"use {new}")


def test_new_spellings_do_not_warn(capsys):
    for args in (["sim", "--config", "x", "--out", "y.mcap"], ["plot", "x.mcap", "--plot-dir", "d"],
                 ["scenario", "step", "--plot", "p.png"], ["cmd", "mission", "--vehicle-id", "g500"],
                 ["sim", "--", "--vehicle"]):
        assert warn_deprecated(args) == []
    assert capsys.readouterr().err == ""


def test_deprecated_alias_still_works_end_to_end():
    r = auv("config", "show", "--json", "--vehicle", "config/girona500.toml")
    assert r.returncode == 0 and r.stdout.lstrip().startswith("{"), r.stderr
    assert r.stderr == "auv: warning: --vehicle is deprecated for auv config show: use --config\n"
    assert auv("config", "show", "--json", "--config", "config/girona500.toml").stdout == r.stdout


def test_device_option_choices_are_case_insensitive():
    from common.tomlconf import from_dict
    from drivers.registry import DRIVERS

    _drv, cfg_cls = DRIVERS["dvl"].load()
    assert from_dict(cfg_cls, {"format": "pd0"}, "<dvl options>").format == "PD0"
    assert from_dict(cfg_cls, {"format": "Pd6"}, "<dvl options>").format == "PD6"
