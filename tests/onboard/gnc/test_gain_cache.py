"""The on-disk cache of derived gains: keyed by everything the design depends on, atomic,
and a corrupt entry is ignored and rewritten."""

from __future__ import annotations

import dataclasses

import pytest

from onboard.gnc.control import gain_cache as gc
from onboard.gnc.control.controllers import _GAIN_CACHE, ControlConfig
from onboard.gnc.control.tuning import MAX_VELOCITY, MAX_WRENCH, TuningTargets, derive_gains
from vehicle.model import VehicleModel
from vehicle.params import load_vehicle


@pytest.fixture(scope="module")
def vehicle():
    return load_vehicle()


@pytest.fixture(scope="module")
def gains(vehicle):
    return derive_gains(VehicleModel(vehicle), 20.0)


def key(vehicle, rate=20.0, vmax=MAX_VELOCITY, wmax=MAX_WRENCH, targets=TuningTargets()):
    return gc.cache_key(vehicle, rate, vmax, wmax, targets)


def test_a_changed_config_changes_the_key(vehicle):
    k = key(vehicle)
    assert k == key(vehicle) and len(k) == 64
    hy = vehicle.hydrodynamics
    heavier = dataclasses.replace(vehicle, hydrodynamics=dataclasses.replace(
        hy, added_mass=(hy.added_mass[0] * 1.01, *hy.added_mass[1:])))
    others = {key(heavier), key(vehicle, rate=20.5), key(vehicle, vmax=(0.6, *MAX_VELOCITY[1:])),
              key(vehicle, wmax=(*MAX_WRENCH[:3], 40.0)), key(vehicle, targets=TuningTargets(overshoot_pct=4.0))}
    assert len(others) == 5 and k not in others


def test_round_trip_is_exact(gains):
    k = "0" * 64
    text = gc.encode(k, gains)
    assert "Infinity" not in text and "NaN" not in text
    assert gc.decode(k, text) == gains
    with pytest.raises(ValueError):
        gc.decode("1" * 64, text)   # another key's file


def test_cached_derives_once_then_reads_and_rewrites_a_corrupt_entry(tmp_path, gains):
    calls = []

    def derive():
        calls.append(1)
        return gains
    k = "a" * 64
    assert gc.cached_gains(k, derive, tmp_path) == gains and len(calls) == 1
    path = tmp_path / f"{k}.json"
    good = path.read_text()
    assert [p.name for p in tmp_path.iterdir()] == [path.name]   # no temporary file left behind
    assert gc.cached_gains(k, derive, tmp_path) == gains and len(calls) == 1   # from the file
    for bad in ("", "{not json", good[: len(good) // 2], good.replace('"velocity"', '"velocitx"'), "[1, 2]",
                good.replace(str(gains.velocity["surge"].kp), '"fast"')):
        path.write_text(bad)
        assert gc.cached_gains(k, derive, tmp_path) == gains
        assert path.read_text() == good      # rewritten
    assert len(calls) == 7


def test_control_config_uses_the_cache_dir(tmp_path, monkeypatch, vehicle, gains):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert gc.cache_dir() == tmp_path / "auv-onboard" / "gains"
    _GAIN_CACHE.clear()
    model = VehicleModel(vehicle)
    assert ControlConfig().gains(model) == gains          # 20 Hz: shipped, nothing written
    assert not (tmp_path / "auv-onboard").exists()
    _GAIN_CACHE.clear()
    # a rate that is not shipped: derived and cached, then read back
    g = ControlConfig(rate=25.0).gains(model)
    files = list((tmp_path / "auv-onboard" / "gains").glob("*.json"))
    assert g.rate == 25.0 and len(files) == 1 and files[0].stem == key(vehicle, rate=25.0)
    _GAIN_CACHE.clear()
    assert ControlConfig(rate=25.0).gains(model) == g
    _GAIN_CACHE.clear()


def test_shipped_entries_are_the_current_derivation(vehicle):
    """The files under derived/ are what the code derives today for the default vehicle (else:
    python -m onboard.gnc.control.gain_cache --write-shipped)."""
    fresh = gc.shipped_entries()
    assert sorted(p.stem for p in gc.SHIPPED_DIR.glob("*.json")) == sorted(fresh), \
        "stale shipped gains: run python -m onboard.gnc.control.gain_cache --write-shipped"
    for k, g in fresh.items():
        shipped = gc.decode(k, (gc.SHIPPED_DIR / f"{k}.json").read_text())
        assert shipped.rate in gc.SHIPPED_RATES and shipped.plants == g.plants and shipped.targets == g.targets
        for loop in ("velocity", "pose", "position"):
            for dof, pg in g.loop(loop).items():
                for name in ("kp", "ki", "kd", "i_limit", "out_limit"):
                    assert getattr(shipped.loop(loop)[dof], name) == pytest.approx(getattr(pg, name), rel=1e-9)
                assert shipped.predictions[loop][dof].overshoot_pct == pytest.approx(
                    g.predictions[loop][dof].overshoot_pct, rel=1e-6, abs=1e-9)


def test_without_the_tuning_maths_shipped_gains_load_and_others_say_what_to_install(tmp_path, monkeypatch,
                                                                                   vehicle, gains):
    import builtins
    real_import = builtins.__import__

    def no_control(name, *a, **kw):
        if name.split(".")[0] == "control":
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return real_import(name, *a, **kw)
    monkeypatch.setattr(builtins, "__import__", no_control)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    _GAIN_CACHE.clear()
    model = VehicleModel(vehicle)
    try:
        assert ControlConfig().gains(model) == gains
        with pytest.raises(gc.GainsUnavailable) as e:
            ControlConfig(rate=37.0).gains(model)
        assert str(e.value) == ("no derived gains for this vehicle at 37 Hz (shipped: the default vehicle at 10, "
                                "20, 50, 100 Hz), and deriving them needs control: pip install "
                                "'auv-onboard[shore]' (derived once, then cached)")
        # another missing module is not the tuning maths: it propagates as it is
        with pytest.raises(ModuleNotFoundError):
            gc.cached_gains("c" * 64, lambda: real_import("no_such_module_xyz"), tmp_path, rate=37.0)
    finally:
        _GAIN_CACHE.clear()


def test_an_unwritable_cache_only_costs_the_derivation(tmp_path, gains):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert gc.cached_gains("b" * 64, lambda: gains, blocker / "sub") == gains
