"""Every bench in bench/ runs briefly (small sizes, short windows) and reports every figure.

Each is run as a user runs it (``python bench/<name>.py --json``): it must exit 0 and print one
strict JSON object (no NaN / Infinity tokens) whose figures are all present and finite: a null,
a NaN or an empty result table fails. No figure's value is asserted (timings vary with the
machine): only that it exists.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

BENCHES = {
    "drivers": ["--seconds", "0.05", "--samples", "20"],
    "fuzz": ["--inputs", "300"],
    "lines": ["--scans", "5"],
    "sim_speed": ["--seconds", "5", "--batch", "3"],
    "soak": ["--hours", "0.012", "--cycle", "40"],
    # the real-time settings' path too (granted as root, else refused with a warning)
    "runtime": ["--quick", "--seconds", "2", "--warmup", "2", "--rt-priority", "1", "--cpu-latency-us", "0"],
    "runtime --lockstep": ["--lockstep", "--quick"],
}


def _refuse(token: str):
    raise ValueError(f"{token} is not JSON")


def missing(value, path: str = "") -> list[str]:
    """Paths of the null, non-finite or empty figures in a bench's JSON."""
    if value is None:
        return [path]
    if isinstance(value, float) and not math.isfinite(value):
        return [path]
    if isinstance(value, dict):
        return [p for k, v in value.items() for p in missing(v, f"{path}.{k}")]
    if isinstance(value, list):
        if not value:
            return [f"{path} (empty)"]
        return [p for i, v in enumerate(value) for p in missing(v, f"{path}[{i}]")]
    return []


@pytest.mark.timeout(240)
@pytest.mark.parametrize("name", sorted(BENCHES))
def test_bench_runs_briefly_and_reports_every_figure(name):
    script = name.split()[0]
    p = subprocess.run([sys.executable, f"bench/{script}.py", "--json", *BENCHES[name]], cwd=ROOT,
                       capture_output=True, text=True, timeout=220)
    assert p.returncode == 0, p.stderr[-3000:]
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 1, p.stdout[-2000:]
    doc = json.loads(lines[0], parse_constant=_refuse)
    tables = [v for v in doc.values() if isinstance(v, list) and v and isinstance(v[0], dict)]
    assert tables, doc
    assert missing(doc) == [], (name, missing(doc))
    if name == "runtime":   # both deployments, each with its figures
        assert {r["mode"] for r in doc["jitter"]} == {"emulated", "hil"}
        assert len(doc["bridge_timing"]) == 1 and doc["latency"][1]["dvl_samples"] > 0
        # what each case ran under: granted, or refused by name
        assert all(r["sched"].startswith(("fifo 1", "other (fifo 1 refused)")) and "qos" in r["sched"]
                   for r in doc["jitter"]), [r["sched"] for r in doc["jitter"]]
    if name == "runtime --lockstep":   # the two scenarios and auv run, each with its figures
        assert [r["case"] for r in doc["lockstep"]] == ["wall-follow", "step", "run"]
        assert all(r["ticks"] > 100 and r["sim_s"] > 5 for r in doc["lockstep"])


def test_missing_finds_what_a_bench_left_out():
    assert missing({"a": [{"x": 1.0, "y": None}], "b": [], "c": {"d": float("nan")}, "e": "-"}) == \
        [".a[0].y", ".b (empty)", ".c.d"]
