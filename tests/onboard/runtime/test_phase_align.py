"""The control tick's phase follows the DVL: jumps while acquiring, slew-limited once locked
(ALIGN_LOCK ensembles in a row inside the band), re-acquired after ALIGN_UNLOCK in a row outside."""
from types import SimpleNamespace

import pytest

from common.clock import Ticker
from onboard.runtime.control import ControlLoop
from vehicle.model import VehicleModel
from vehicle.params import load_vehicle

MODEL = VehicleModel(load_vehicle())


def _loop(period=0.01):
    cl = ControlLoop(SimpleNamespace(model=MODEL), controller=None, controller_name="position")
    cl.ticker = Ticker(SimpleNamespace(now=lambda: 0.0), period, start=0.0)
    return cl


def _lag(cl, t_ingest):
    return (cl.ticker.next_deadline - t_ingest) % cl.ticker.period


def test_first_ensemble_sets_the_phase_at_once():
    cl = _loop()
    cl.align(0.0062)                      # tick due 3.8 ms after the ensemble
    assert _lag(cl, 0.0062) == pytest.approx(ControlLoop.ALIGN_LAG)
    assert cl.phase_shifts == 1


def _locked(period=0.01):
    cl = _loop(period)
    for k in range(ControlLoop.ALIGN_LOCK):
        cl.align(0.0100 + k * 0.2 - ControlLoop.ALIGN_LAG)   # inside the band: no shift
    assert cl.phase_locked and cl.phase_shifts == 0
    return cl


def test_a_late_first_ensemble_is_corrected_by_the_next_one():
    """A cold start ingests the first ensemble 3 ms late: the next one, on time, sets the phase
    again at once instead of slewing 0.3 ms per ensemble for 2 s."""
    cl = _loop()
    cl.align(0.2062 + 0.003)
    assert not cl.phase_locked
    cl.align(0.0062 + 2 * 0.2)                     # on time: out of the band, set again
    assert _lag(cl, 0.0062 + 2 * 0.2) == pytest.approx(ControlLoop.ALIGN_LAG) and not cl.phase_locked
    for k in range(3, 3 + ControlLoop.ALIGN_LOCK):
        cl.align(0.0062 + k * 0.2)
    assert cl.phase_shifts == 2 and cl.phase_locked


def test_locked_one_late_ensemble_moves_the_phase_by_the_slew_at_most():
    cl = _locked()
    t0 = cl.ticker.t0
    cl.align(3.0 - ControlLoop.ALIGN_LAG + 0.002)   # 2 ms late, once
    assert abs(cl.ticker.t0 - t0) == pytest.approx(ControlLoop.ALIGN_SLEW) and cl.phase_locked
    cl.align(3.2 - ControlLoop.ALIGN_LAG)            # back on time: inside the band again
    assert cl.phase_locked and cl.phase_shifts == 1


def test_a_lasting_phase_change_is_reacquired():
    """The DVL restarted 4 ms later: ALIGN_UNLOCK slewed ensembles, then one jump onto it."""
    cl = _locked()
    t = [3.0 + k * 0.2 + 0.004 - ControlLoop.ALIGN_LAG for k in range(ControlLoop.ALIGN_UNLOCK + 1)]
    for x in t[:-1]:
        cl.align(x)
    assert not cl.phase_locked and cl.phase_shifts == ControlLoop.ALIGN_UNLOCK
    cl.align(t[-1])
    assert _lag(cl, t[-1]) == pytest.approx(ControlLoop.ALIGN_LAG)


def test_tracking_moves_the_phase_by_at_most_the_slew_per_ensemble():
    cl = _locked()
    t0 = cl.ticker.t0
    cl.align(0.0100 - ControlLoop.ALIGN_LAG + 0.004)  # the DVL's phase moved by 4 ms
    assert abs(cl.ticker.t0 - t0) == pytest.approx(ControlLoop.ALIGN_SLEW)
    lags = []
    for k in range(2, 30):
        cl.align(0.004 + k * 0.01 - ControlLoop.ALIGN_LAG)
        lags.append(_lag(cl, 0.004 + k * 0.01 - ControlLoop.ALIGN_LAG))
    assert abs(lags[-1] - ControlLoop.ALIGN_LAG) <= ControlLoop.ALIGN_BAND + 1e-9


def test_within_the_band_nothing_moves():
    cl = _loop()
    cl.align(0.0100 - ControlLoop.ALIGN_LAG - 0.0004)
    assert cl.phase_shifts == 0 and cl.ticker.t0 == 0.0
