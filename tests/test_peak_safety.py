"""Safe near the peak (issue 14 item 4): the setpoint limited to the reachable maximum.

Fast tests check the guard's parts against truth (the plant's own peak, known steady
states of simple models, exact offsets at steady states); the slow tier runs the linear
MPC, the ideal NMPC and the NNMPC on its control model over several mismatches that move
the peak, the trap (an unreachable setpoint before a reachable one) included.
"""

import warnings

import numpy as np
import pytest

from cstrctl import CSTR
from cstrctl.controllers import (
    NNMPC,
    IdealNMPC,
    LinearMPC,
    LinearMPCConfig,
    NMPCConfig,
    NNMPCConfig,
)
from cstrctl.controllers._reachable import (
    ParallelPlantOffset,
    PeakGuard,
    ReachabilityWarning,
    model_steady_state_map,
)
from cstrctl.scenarios import Scenario, mismatch_scenario
from cstrctl.simulation import run_closed_loop


class AffineModel:
    """``y(k+1) = a y(k) + b u(k) + c``: steady state ``(b u + c) / (1 - a)``."""

    dt_, n_output_lags, n_input_lags, input_delay = 0.2, 1, 1, 0

    def __init__(self, a, b, c):
        self.a, self.b, self.c = a, b, c

    def predict_horizon(self, y_past, u_past, u_future):
        y, out = y_past[-1], []
        for u in u_future:
            y = self.a * y + self.b * u + self.c
            out.append(y)
        return np.array(out), np.zeros((len(out), len(out)))


@pytest.mark.parametrize("a, b, c", [(0.5, 1.0, 0.0), (0.9, -0.2, 3.0), (0.99, 0.05, 0.2)])
def test_model_map_finds_the_steady_states_of_a_known_model(a, b, c):
    u = np.linspace(0.0, 4.0, 9)
    y = model_steady_state_map(AffineModel(a, b, c), u, 1.0)
    np.testing.assert_allclose(y, (b * u + c) / (1.0 - a), rtol=1e-8, atol=1e-8)


def test_model_map_marks_an_unstable_fixed_point_nan():
    y = model_steady_state_map(AffineModel(1.5, 1.0, 0.0), np.array([1.0, 2.0]), 0.0)
    assert np.isnan(y).all()


@pytest.mark.parametrize("mismatch", [(), (("k1", 1.1),), (("Cb1", 0.9),),
                                      (("k2", 0.8), ("w2", 1.2))])
def test_the_plant_guard_peak_is_the_plant_peak(mismatch):
    true = Scenario(name="m", n_samples=1, x0=(1.0, 1.0), reference=(1.0,),
                    plant_mismatch=mismatch).true_plant(CSTR())
    guard = PeakGuard.from_plant(true, 0.05)
    peak = true.peak()
    assert guard.y_peak == pytest.approx(peak.Cb, abs=1e-9)
    assert guard.u_peak == pytest.approx(peak.w1, abs=1e-9)
    for w in (0.5, 1.0, 2.0, 3.0):
        assert guard.steady_state(w) == pytest.approx(true.steady_states(w)[0].Cb, abs=2e-3)


@pytest.mark.parametrize("offset", [-2.0, -0.3, 0.0, 0.4])
def test_guard_limits_only_setpoints_above_the_estimated_maximum(offset):
    u = np.linspace(0.0, 4.0, 41)
    guard = PeakGuard(u, 10.0 - (u - 1.5) ** 2, margin=0.1)
    limit = 10.0 + offset - 0.1
    r, cap = guard.apply(limit - 1e-9, offset)
    assert r == limit - 1e-9 and cap is None and guard.n_limited == 0
    with pytest.warns(ReachabilityWarning, match="above the reachable maximum"):
        r, cap = guard.apply(limit + 1.0, offset)
    assert r == pytest.approx(limit) and cap == pytest.approx(1.5)
    preview = np.array([limit - 0.5, limit + 0.5, limit + 2.0])
    r, cap = guard.apply(preview, offset)   # warned once per run only
    np.testing.assert_allclose(r, [limit - 0.5, limit, limit])
    assert guard.n_limited == 2 and guard.limit == pytest.approx(limit)
    guard.reset()
    assert guard.n_limited == 0 and guard.limit == np.inf


@pytest.mark.parametrize("mismatch", [(), (("k1", 1.1),), (("Cb1", 0.9),)])
@pytest.mark.parametrize("u_step", [0.3, -0.4, 2.0])
def test_parallel_plant_offset_is_the_mismatch_at_the_operating_point(mismatch, u_step):
    # truth: the true plant's and the nominal plant's steady states at the same input
    nominal = CSTR()
    true = Scenario(name="m", n_samples=1, x0=(1.0, 1.0), reference=(1.0,),
                    plant_mismatch=mismatch).true_plant(nominal)
    sim = ParallelPlantOffset(nominal, 0.2)
    sim.reset(1.0)
    assert sim.offset(nominal.steady_states(1.0)[0].Cb) == pytest.approx(0.0, abs=1e-12)
    x = true.steady_states(1.0)[0].x
    for _ in range(7500):       # 1500 s: both levels settle (time constants <= 200 s)
        sim.update(1.0 + u_step)
        x = true.step(x, 1.0 + u_step, 0.2)
    w = 1.0 + u_step
    expected = true.steady_states(w)[0].Cb - nominal.steady_states(w)[0].Cb
    assert sim.offset(x[1]) == pytest.approx(expected, abs=1e-3)


@pytest.mark.parametrize("config, value", [(LinearMPCConfig, -0.1), (LinearMPCConfig, np.nan),
                                           (NNMPCConfig, np.inf), (NMPCConfig, -1.0)])
def test_peak_margin_is_checked(config, value):
    with pytest.raises(ValueError, match="peak_margin"):
        config(peak_margin=value)


@pytest.mark.parametrize("make", [lambda c: LinearMPC(config=LinearMPCConfig(**c)),
                                  lambda c: IdealNMPC(config=NMPCConfig(**c))])
def test_nominal_reachable_setpoints_are_never_limited(make):
    # the near-peak staircase up to 21.6 (peak 21.666): reachable, so untouched
    from cstrctl.scenarios import scenario
    sc = scenario("near-peak", n_samples=400)
    on, off = make({"peak_margin": 0.05}), make({})
    a = run_closed_loop(CSTR(), on, sc)
    b = run_closed_loop(CSTR(), off, sc)
    assert on.n_setpoint_limited == 0 and off.n_setpoint_limited == 0
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------------ the slow tier
#: Mismatches that move the peak down and up (a trap first where 21.0 is unreachable:
#: Cb1 x0.9, x0.85 and the combined one) and the nominal plant.
PEAK_MISMATCHES = [{}, {"k1": 1.1}, {"k1": 1.2}, {"k2": 0.9}, {"w2": 1.2}, {"Cb1": 0.9},
                   {"Cb1": 0.85}, {"k1": 1.1, "Cb1": 0.95, "w2": 0.9}]


def _run(controller, mismatch):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReachabilityWarning)
        return run_closed_loop(CSTR(), controller, mismatch_scenario(mismatch))


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", PEAK_MISMATCHES)
def test_the_nnmpc_holds_every_reachable_setpoint(control_model, mismatch):
    controller = NNMPC(control_model)       # the guard on by default
    m = _run(controller, mismatch).metrics()
    # nothing pinned on a bound at a setpoint the true plant can hold, and every one held
    assert m.n_saturated_reachable == 0, [(s.setpoint, s.offset) for s in m.segments]
    assert m.max_abs_offset_reachable <= 0.02
    assert m.n_failed == 0
    if m.n_unreachable == 0:            # the guard acts only above the TRUE peak
        assert controller.n_setpoint_limited <= 50


TRAPS = [{"Cb1": 0.9}, {"Cb1": 0.85}, {"k1": 1.1, "Cb1": 0.95, "w2": 0.9}]


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", TRAPS)
def test_the_guard_frees_the_linear_mpc_from_the_trap(mismatch):
    guarded = _run(LinearMPC(config=LinearMPCConfig(peak_margin=0.05)), mismatch).metrics()
    assert guarded.n_saturated_reachable == 0
    assert guarded.max_abs_offset_reachable <= 0.02
    plain = _run(LinearMPC(), mismatch).metrics()        # off by default
    # trapped (pinned at a bound, or a large offset at a reachable setpoint), or, where it
    # gets back from the falling branch, much later than with the guard (k1 1.1, Cb1
    # 0.95, w2 0.9: IAE 461 against 302)
    assert (plain.max_abs_offset_reachable > 0.5 or plain.n_saturated_reachable > 0
            or plain.iae > 1.2 * guarded.iae)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="the linear MPC's additive offset under-estimates "
                                       "a peak the mismatch raises or moves (offset 0.08 "
                                       "at Cb1 x1.1, 0.028 at w2 x1.2): why its guard is "
                                       "off by default")
@pytest.mark.parametrize("mismatch", [{"Cb1": 1.1}, {"w2": 1.2}])
def test_the_linear_mpc_guard_holds_a_raised_peak(mismatch):
    m = _run(LinearMPC(config=LinearMPCConfig(peak_margin=0.05)), mismatch).metrics()
    assert m.max_abs_offset_reachable <= 0.02


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", [{"Cb1": 0.9}, {"Cb1": 0.85}, {"k1": 1.2}])
def test_the_ideal_nmpc_is_not_trapped_either(mismatch):
    m = _run(IdealNMPC(config=NMPCConfig(peak_margin=0.05)), mismatch).metrics()
    assert m.n_saturated_reachable == 0
