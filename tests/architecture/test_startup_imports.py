"""Start-up: ``auv run`` and the scenarios do not import the heavy modules they do not use
(python-control, scipy.signal, scipy.stats, matplotlib: together about 2 s of start-up).

Each command runs in a fresh interpreter with an empty gain cache (a temporary cache dir): the
default vehicle's gains are shipped, so none derives them. The check is on ``sys.modules`` at
its end, never on timings."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("matplotlib", "control", "scipy.signal", "scipy.stats")
PROBE = """
import contextlib, io, json, sys
from cli.app import run_app
with contextlib.redirect_stdout(io.StringIO()):
    rc = run_app(json.loads(sys.argv[1]))
print(json.dumps({"rc": rc, "loaded": [m for m in json.loads(sys.argv[2]) if m in sys.modules]}))
"""
COMMANDS = {
    "run": ["run", "--emulated", "--lockstep", "--no-zenoh", "--no-record", "--duration", "0.5"],
    "step": ["scenario", "step", "--lockstep"],
    "wall-follow": ["scenario", "wall-follow", "--lockstep", "--duration", "10"],
}


def probe(args: list[str], cache: Path) -> dict:
    env = {**os.environ, "XDG_CACHE_HOME": str(cache), "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-c", PROBE, json.dumps(args), json.dumps(HEAVY)], cwd=ROOT,
                       capture_output=True, text=True, timeout=400, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def cache(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("xdg")


@pytest.mark.timeout(900)
@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_heavy_modules_are_not_imported(name, cache):
    r = probe(COMMANDS[name], cache)
    assert r["rc"] == 0
    assert r["loaded"] == [], f"auv {' '.join(COMMANDS[name])} imported {r['loaded']}"
    assert not (cache / "auv-onboard").exists()    # shipped gains: nothing derived nor cached
