"""Packaging: the wheel built from this tree, installed non-editable into a fresh venv that holds
the onboard set and nothing else, works from another directory: ``auv config check`` finds the
packaged default config (``share/auv-onboard`` of the venv, not the source tree) and a 5 s
lockstep ``auv run --emulated`` records, with the shipped gains (no python-control, scipy or
matplotlib there).

The wheel's dependencies are not downloaded again (a couple of minutes and 600 MB on a shared
machine): the fresh venv gets exactly the distributions of the closure of the wheel's own
``Requires-Dist`` (no extras), linked from the running venv, and ``pip check`` confirms the set
is complete. A requirement the onboard code needs but the wheel does not declare therefore fails
here, as it would on a vehicle computer. The wheel itself is built offline (``--no-index`` with
the machine's local package files for the build backend, when it has them).
"""

from __future__ import annotations

import importlib.metadata as md
import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parent.parent
LOCAL_FILES = [d for d in ("/opt/pypi/files", "/opt/pypi-more/files") if os.path.isdir(d)]
SHORE_ONLY = ("control", "scipy", "matplotlib", "pygame", "dask")

pytestmark = [pytest.mark.install, pytest.mark.slow]


def _run(cmd, ok=True, **kw) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=kw.pop("timeout", 300), **kw)
    if ok:
        assert r.returncode == 0, (cmd, r.stdout[-2000:], r.stderr[-2000:])
    return r


def requirement_closure(requires: list[str]) -> dict[str, md.Distribution]:
    """The installed distributions that ``requires`` (Requires-Dist lines, no extras) pull in,
    transitively, with their markers evaluated for this interpreter."""
    env = default_environment()
    out: dict[str, md.Distribution] = {}
    todo = [(r, frozenset()) for r in requires]
    while todo:
        line, extras = todo.pop()
        req = Requirement(line)
        if req.marker is not None and not any(req.marker.evaluate({**env, "extra": e}) for e in (extras or {""})):
            continue
        name = canonicalize_name(req.name)
        if name in out:
            continue
        dist = md.distribution(req.name)
        out[name] = dist
        todo += [(r, frozenset(req.extras)) for r in (dist.requires or [])]
    return out


def _link_distribution(dist: md.Distribution, site: Path) -> None:
    """Symlink every top-level entry of ``dist``'s files (package folders, modules, dist-info)
    that lives in site-packages (scripts under ../../bin are left out)."""
    for top in sorted({f.parts[0] for f in dist.files or () if f.parts and f.parts[0] != ".."}):
        src = Path(dist.locate_file(top))
        dst = site / top
        if src.exists() and not dst.exists():
            dst.symlink_to(src)


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("install")
    build = [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(d / "dist"), str(ROOT)]
    if LOCAL_FILES:
        build[4:4] = ["--no-index", *[a for f in LOCAL_FILES for a in ("--find-links", f)]]
    _run(build)
    (wheel,) = (d / "dist").glob("auv_onboard-*.whl")
    env_dir = d / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    _run([str(py), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index", str(wheel)])
    site = Path(_run([str(py), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"]).stdout.strip())
    requires = json.loads(_run([str(py), "-c", "import importlib.metadata as m, json; "
                                "print(json.dumps(m.requires('auv-onboard')))"]).stdout)
    onboard = [r for r in requires if "extra ==" not in r]
    for dist in requirement_closure(onboard).values():
        _link_distribution(dist, site)
    return env_dir


def _env(tmp_path: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("AUV_CONFIG", "PYTHONPATH")}
    env["XDG_CONFIG_HOME"] = str(tmp_path / "xdg")   # nothing there: the packaged default
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")  # no cached gains: the shipped ones
    return env


def test_the_onboard_set_is_complete_and_holds_no_shore_package(installed, tmp_path):
    py = str(installed / "bin" / "python")
    r = _run([py, "-m", "pip", "check"], ok=False, cwd=tmp_path)
    assert r.returncode == 0 and "No broken requirements" in r.stdout, (r.stdout, r.stderr)
    code = ("import importlib.util as u, json, sys; "
            f"print(json.dumps([m for m in {list(SHORE_ONLY)!r} if u.find_spec(m) is not None]))")
    assert json.loads(_run([py, "-c", code], cwd=tmp_path, env=_env(tmp_path)).stdout) == []


def test_config_check_and_a_lockstep_run_from_another_directory(installed, tmp_path):
    auv = str(installed / "bin" / "auv")
    env = _env(tmp_path)
    where = _run([str(installed / "bin" / "python"), "-c",
                  "import cli, vehicle.params as p; print(cli.__file__); print(p.CONFIG_DIR)"],
                 cwd=tmp_path, env=env).stdout.split()
    assert all(Path(w).is_relative_to(installed) for w in where), where   # not this checkout
    r = _run([auv, "config", "check"], cwd=tmp_path, env=env)
    if not Path("/etc/auv-onboard/girona500.toml").exists():
        assert r.stdout.strip() == f"{installed / 'share/auv-onboard/config/girona500.toml'}: ok"
    r = _run([auv, "run", "--emulated", "--lockstep", "--duration", "5", "--no-zenoh", "--out", "r.mcap",
              "--log-level", "warning"], cwd=tmp_path, env=env)
    summary = json.loads(r.stdout.splitlines()[-1])
    assert summary["ticks"] >= 90 and summary["recording"]["messages"] > 0 and (tmp_path / "r.mcap").exists()
    assert not (tmp_path / "cache" / "auv-onboard" / "gains").exists()   # shipped, nothing derived
    assert _run([auv, "--version"], env=env).stdout.strip() == "auv-onboard 0.1.0"


def test_what_needs_the_shore_extra_says_so_in_one_line(installed, tmp_path):
    auv = str(installed / "bin" / "auv")
    env = _env(tmp_path)
    cfg = installed / "share/auv-onboard/config/girona500.toml"
    text = cfg.read_text()
    assert "[runtime]" not in text   # the defaults (20 Hz)
    (tmp_path / "v.toml").write_text(text + f'\n[runtime]\ncontrol_rate = "37 Hz"\nenvironment = "{cfg.parent / "tank.toml"}"\n')
    r = _run([auv, "run", "--config", "v.toml", "--emulated", "--lockstep", "--duration", "1", "--no-zenoh",
              "--out", "r.mcap"], ok=False, cwd=tmp_path, env=env)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.splitlines() == [
        "auv: error: no derived gains for this vehicle at 37 Hz (shipped: the default vehicle at 10, 20, 50, "
        "100 Hz), and deriving them needs control: pip install 'auv-onboard[shore]' (derived once, then cached)"]
    assert not (tmp_path / "r.mcap").exists()
    r = _run([auv, "tune"], ok=False, cwd=tmp_path, env=env)
    assert r.returncode == 1
    assert r.stderr.splitlines() == [
        "auv: error: control is not installed (an optional dependency): pip install 'auv-onboard[shore]'"]
