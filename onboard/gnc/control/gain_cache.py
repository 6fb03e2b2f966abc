"""Derived controller gains cached on disk, so a process does not redo the design at start-up.

:func:`onboard.gnc.control.tuning.derive_gains` takes 1-2 s (bisections on step responses, and
importing python-control); its result depends only on the vehicle parameters, the control rate,
the velocity and wrench limits, the tuning targets and the tuning code itself. The cache key is
a SHA-256 of all of them (the code as the bytes of ``tuning.py`` and ``pid.py``), so a changed
config or a changed design rule misses and derives afresh.

Lookup: the entries shipped with the package (``derived/``: the default vehicle at the rates of
:data:`SHIPPED_RATES`, so an onboard install without python-control -- the ``[shore]`` extra --
runs the shipped vehicle), then one JSON file per key in ``$XDG_CACHE_HOME/auv-onboard/gains``
(else ``~/.cache/auv-onboard``), then the derivation. Without python-control a key that is in
neither raises :class:`GainsUnavailable` (one line: what to install). The shipped entries are
regenerated with ``python -m onboard.gnc.control.gain_cache --write-shipped``; a test fails when
they no longer match the code or the default vehicle.

Cache files are written to a temporary file and renamed (a reader never sees half a file; two processes writing
the same key write the same bytes). An entry that cannot be read or parsed, or whose content
does not rebuild a :class:`ControlGains` for the same key, is ignored, derived again and
rewritten. A cache directory that cannot be written only costs the derivation next time.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import tempfile
from dataclasses import fields
from pathlib import Path
from typing import Any, Callable

from common.tomlconf import ConfigError
from onboard.gnc.control.pid import PidGains
from onboard.gnc.control.tuning import LOOPS, ControlGains, DofPlant, Prediction, TuningTargets

log = logging.getLogger(__name__)

FORMAT = 1
_CODE = (Path(__file__).with_name("tuning.py"), Path(__file__).with_name("pid.py"))
_PID = ("kp", "ki", "kd", "i_limit", "out_limit")
SHIPPED_DIR = Path(__file__).with_name("derived")
SHIPPED_RATES = (10.0, 20.0, 50.0, 100.0)   # Hz: the default, the bench's 100 Hz, and round steps
_TUNING_MODULES = ("control", "scipy", "matplotlib")   # what the derivation imports


class GainsUnavailable(ConfigError):
    """Gains that are neither shipped nor cached, on an install without the tuning maths."""

    def __init__(self, rate: float, missing: str):
        super().__init__("control", "rate", "")
        self.message = (f"no derived gains for this vehicle at {rate:g} Hz (shipped: the default vehicle at "
                        f"{', '.join(f'{r:g}' for r in SHIPPED_RATES)} Hz), and deriving them needs {missing}: "
                        f"pip install 'auv-onboard[shore]' (derived once, then cached)")
        self.args = (self.message,)

    def __str__(self) -> str:
        return self.message


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "auv-onboard" / "gains"


def cache_key(params: Any, rate: float, max_velocity, max_wrench, targets: TuningTargets) -> str:
    """SHA-256 over the inputs of the design (their reprs: floats round-trip exactly) and its code."""
    h = hashlib.sha256()
    h.update(repr((FORMAT, params, float(rate), tuple(map(float, max_velocity)), tuple(map(float, max_wrench)),
                   targets)).encode())
    for p in _CODE:
        h.update(p.read_bytes())
    return h.hexdigest()


def _f(x: float) -> float | str:
    """JSON has no infinity (a margin of an open loop that never crosses): a string for those."""
    x = float(x)
    return x if math.isfinite(x) else repr(x)


def _uf(x) -> float:
    if isinstance(x, str) and x in ("inf", "-inf", "nan"):
        return float(x)
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ValueError(f"not a number: {x!r}")
    return float(x)


def encode(key: str, g: ControlGains) -> str:
    def pred(p: Prediction) -> dict:
        d = {f.name: _f(getattr(p, f.name)) for f in fields(p) if f.name != "closed_loop_poles"}
        d["closed_loop_poles"] = [[_f(z.real), _f(z.imag)] for z in p.closed_loop_poles]
        return d
    doc = {"format": FORMAT, "key": key, "rate": _f(g.rate),
           **{loop: {dof: [_f(getattr(pg, n)) for n in _PID] for dof, pg in g.loop(loop).items()} for loop in LOOPS},
           "predictions": {loop: {dof: pred(p) for dof, p in ps.items()} for loop, ps in g.predictions.items()},
           "plants": {dof: {f.name: getattr(p, f.name) if f.name == "dof" else _f(getattr(p, f.name))
                            for f in fields(p)} for dof, p in g.plants.items()},
           "targets": {f.name: getattr(g.targets, f.name) for f in fields(g.targets)}}
    return json.dumps(doc, allow_nan=False, sort_keys=True)


def decode(key: str, text: str) -> ControlGains:
    """The gains of a cache file; ValueError (or KeyError / TypeError) when it is not one for ``key``."""
    doc = json.loads(text)
    if doc.get("format") != FORMAT or doc.get("key") != key:
        raise ValueError("another format or key")

    def pred(d: dict) -> Prediction:
        poles = tuple(complex(_uf(re), _uf(im)) for re, im in d["closed_loop_poles"])
        return Prediction(**{f.name: _uf(d[f.name]) for f in fields(Prediction) if f.name != "closed_loop_poles"},
                          closed_loop_poles=poles)

    tables = {loop: {dof: PidGains(**dict(zip(_PID, map(_uf, v), strict=True))) for dof, v in doc[loop].items()}
              for loop in LOOPS}
    plants = {dof: DofPlant(**{f.name: str(p["dof"]) if f.name == "dof" else _uf(p[f.name])
                               for f in fields(DofPlant)}) for dof, p in doc["plants"].items()}
    targets = TuningTargets(**{f.name: doc["targets"][f.name] for f in fields(TuningTargets)})
    preds = {loop: {dof: pred(p) for dof, p in ps.items()} for loop, ps in doc["predictions"].items()}
    return ControlGains(rate=_uf(doc["rate"]), **tables, predictions=preds, plants=plants, targets=targets)


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _read(key: str, path: Path) -> ControlGains | None:
    try:
        return decode(key, path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:  # corrupt: derive and rewrite
        log.warning("gain cache %s ignored (%s: %s); deriving again", path, type(e).__name__, e)
        return None


def cached_gains(key: str, derive: Callable[[], ControlGains], directory: Path | None = None,
                 shipped: Path | None = SHIPPED_DIR, rate: float = math.nan) -> ControlGains:
    """The gains for ``key``: shipped, else from the cache, else ``derive()`` (then stored).
    ``rate`` only names the case in :class:`GainsUnavailable`."""
    if shipped is not None and (g := _read(key, shipped / f"{key}.json")) is not None:
        return g
    path = (directory or cache_dir()) / f"{key}.json"
    if (g := _read(key, path)) is not None:
        return g
    try:
        g = derive()
    except ModuleNotFoundError as e:
        if (e.name or "").split(".")[0] not in _TUNING_MODULES:
            raise
        raise GainsUnavailable(rate, e.name) from e
    try:
        _write(path, encode(key, g))
    except OSError as e:
        log.info("gain cache not written (%s)", e)
    return g


def shipped_entries() -> dict[str, ControlGains]:
    """{key: gains} the package ships: the default vehicle and limits at :data:`SHIPPED_RATES`."""
    from onboard.gnc.control.tuning import MAX_VELOCITY, MAX_WRENCH, derive_gains
    from vehicle.model import VehicleModel
    from vehicle.params import load_vehicle

    vehicle = load_vehicle()
    model = VehicleModel(vehicle)
    return {cache_key(vehicle, r, MAX_VELOCITY, MAX_WRENCH, TuningTargets()): derive_gains(model, r)
            for r in SHIPPED_RATES}


def write_shipped(directory: Path = SHIPPED_DIR) -> list[Path]:
    """Derive the shipped entries afresh; entries of other keys (an older design) are removed."""
    entries = shipped_entries()
    for old in directory.glob("*.json"):
        if old.stem not in entries:
            old.unlink()
    out = []
    for key, g in entries.items():
        _write(directory / f"{key}.json", encode(key, g) + "\n")
        out.append(directory / f"{key}.json")
    return out


if __name__ == "__main__":
    import sys
    if sys.argv[1:] != ["--write-shipped"]:
        sys.exit("usage: python -m onboard.gnc.control.gain_cache --write-shipped")
    for p in write_shipped():
        print(p)
