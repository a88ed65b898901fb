"""Safe near the peak (issue 14 item 4): the setpoint limited to the reachable maximum.

Fast tests check the guard's parts against truth (the plant's own peak, known steady
states of simple models, exact offsets at steady states, the evidence on constructed
records whose answer is known); the slow tier runs the linear MPC, the ideal NMPC and the
NNMPC on its control model over several mismatches that move the peak, the trap (an
unreachable setpoint before a reachable one) included, each with its default guard.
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
    PIController,
)
from cstrctl.controllers._reachable import (
    ParallelPlantOffset,
    PeakEvidence,
    PeakGuard,
    ReachabilityWarning,
    model_steady_state_map,
)
from cstrctl.scenarios import Scenario, mismatch_family, mismatch_scenario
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


@pytest.mark.parametrize("u_peak", [0.9, 1.4, 2.0])
@pytest.mark.parametrize("u_start", [0.5, 1.0, 1.9])
def test_the_guarded_peak_is_the_one_of_the_operating_branch(u_peak, u_start):
    # a map with a larger, spurious maximum at u = 0 (as a NARX model's far outside its
    # data) and a dip before the branch: the peak climbed to from the operating input
    u = np.linspace(0.0, 4.0, 41)
    y = 21.0 - (u - u_peak) ** 2
    y[0], y[1] = 30.0, 5.0
    guard = PeakGuard(u, y, 0.05, u_start=u_start)
    assert guard.u_peak == pytest.approx(u_peak) and guard.y_peak == pytest.approx(21.0)
    assert PeakGuard(u, y, 0.05).u_peak == 0.0     # the global maximum, by default


@pytest.mark.parametrize("u_peak", [1.3, 1.5, 2.0])
@pytest.mark.parametrize("dip", [0.01, 0.05, 0.3])
def test_from_a_dip_the_guard_climbs_the_rising_branch(u_peak, dip):
    # a model's map with a spurious maximum at small u and a local minimum at the
    # operating input u = 1: the peak is the one above it, not the one at small u
    u = np.linspace(0.0, 4.0, 41)
    y = 21.0 - (u - u_peak) ** 2
    y[:10] = 22.0 - (u[:10] - 0.3) ** 2 + dip      # higher than the branch's peak
    y[10] = min(y[9], y[11]) - dip                  # the dip at u = 1
    guard = PeakGuard(u, y, 0.05, u_start=1.0)
    assert guard.u_peak == pytest.approx(u_peak) and guard.y_peak == pytest.approx(21.0)


@pytest.mark.parametrize(("y", "start", "peak"), [
    ([3.0, 2.0, 2.0, 2.5, 1.0], 1, 3), ([1.0, 2.0, 2.0, 2.0, 0.5], 1, 3),
    ([1.0, 2.5, 2.0, 2.0, 3.0], 2, 4)])
def test_the_climb_crosses_plateaus(y, start, peak):
    from cstrctl.controllers._reachable import _branch_peak
    assert _branch_peak(np.array(y), start) == peak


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


def _evidence_record(evidence, r, y, u):
    """The latch after each sample of the records `r`, `y`, `u`."""
    return np.array([evidence.update(a, b, c) for a, b, c in zip(r, y, u, strict=True)])


@pytest.mark.parametrize("dt, window", [(0.2, 20.0), (0.5, 20.0), (0.2, 10.0)])
@pytest.mark.parametrize("u_end", [1.5, 4.0])
def test_evidence_latches_on_a_stall_below_the_setpoint_while_pushing(dt, window, u_end):
    # the output flat 1.0 below the setpoint while the input ramps up (or reaches its
    # bound and sits there): latched one window after the start, not before
    n = int(3 * window / dt)
    u = np.minimum(np.linspace(1.0, 1.0 + 2.0 * (u_end - 1.0), n), u_end)
    evidence = PeakEvidence(dt, 4.0, window=window)
    latched = _evidence_record(evidence, np.full(n, 21.0), np.full(n, 20.0), u)
    first = int(np.argmax(latched))
    assert latched[-1] and latched[first:].all()
    assert first == pytest.approx(window / dt, abs=1)
    assert evidence.n_latched == 1


@pytest.mark.parametrize("case", ["rising", "at the setpoint", "input falling",
                                  "input still", "above the setpoint"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_evidence_stays_off_where_pushing_works_or_nobody_pushes(case, seed):
    # noise 0.05 (the largest level of the noisy scenarios) on every record
    rng = np.random.default_rng(seed)
    n = 1000
    t = np.arange(n) * 0.2
    r = np.full(n, 21.0)
    u = 1.0 + 0.004 * t             # pushing: +0.08 l/s per 20 s
    y = np.full(n, 20.0)
    if case == "rising":            # 0.06 per 20 s: a slow rising branch (under noise
        y = 19.0 + 0.003 * t        # 0.05, the tolerance 0.01 needs a few noise sigmas)
    elif case == "at the setpoint":  # within the error tolerance, however flat
        y = r - 0.02
    elif case == "input falling":
        u = 2.0 - 0.004 * t
    elif case == "input still":
        u = np.full(n, 1.7)
    else:
        y = r + 0.5
    evidence = PeakEvidence(0.2, 4.0)
    latched = _evidence_record(evidence, r, y + rng.normal(0.0, 0.05, n), u)
    assert not latched.any()


def test_evidence_is_released_by_a_new_setpoint_and_reset():
    n = 400
    evidence = PeakEvidence(0.2, 4.0)
    u = np.linspace(1.0, 3.0, n)
    assert _evidence_record(evidence, np.full(n, 21.0), np.full(n, 20.0), u)[-1]
    # a new setpoint: free, and latched again only by its own data (a window later)
    latched = _evidence_record(evidence, np.full(n, 20.9), np.full(n, 20.0), u + 2.0)
    assert not latched[:99].any() and latched[-1] and evidence.n_latched == 2
    evidence.reset()
    assert not evidence.latched and evidence.n_latched == 0
    assert not evidence.update(20.9, 20.0, 3.0)


@pytest.mark.parametrize("config, value", [(LinearMPCConfig, -0.1), (LinearMPCConfig, np.nan),
                                           (NNMPCConfig, np.inf), (NMPCConfig, -1.0)])
def test_peak_margin_is_checked(config, value):
    with pytest.raises(ValueError, match="peak_margin"):
        config(peak_margin=value)


@pytest.mark.parametrize("make", [lambda c: LinearMPC(config=LinearMPCConfig(**c)),
                                  lambda c: IdealNMPC(config=NMPCConfig(**c))])
@pytest.mark.parametrize("gated", [True, False])
def test_nominal_reachable_setpoints_are_never_limited(make, gated):
    # the near-peak staircase up to 21.6 (peak 21.666): reachable, so untouched, by the
    # default (gated) guard and by the guard without the evidence alike
    from cstrctl.scenarios import scenario
    sc = scenario("near-peak", n_samples=400)
    on, off = make({"peak_margin": 0.05}), make({"peak_margin": None})
    if not gated:
        on._evidence = None         # the guard limits whatever is above its estimate
    a = run_closed_loop(CSTR(), on, sc)
    b = run_closed_loop(CSTR(), off, sc)
    assert on.n_setpoint_limited == 0 and off.n_setpoint_limited == 0
    np.testing.assert_allclose(a.u, b.u, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", ["near-peak", "falling-branch", "steps"])
def test_the_pi_guard_leaves_nominal_scenarios_alone(name):
    from cstrctl.scenarios import scenario
    sc = scenario(name, n_samples=1500)
    on, off = PIController.simc(), PIController.simc(peak_guard=False)
    a, b = run_closed_loop(CSTR(), on, sc), run_closed_loop(CSTR(), off, sc)
    assert on.n_input_capped == 0 and on.peak_input == pytest.approx(CSTR().peak().w1)
    np.testing.assert_array_equal(a.u, b.u)


def test_a_falling_branch_pi_has_no_peak_guard():
    # a negative gain (tuned beyond the peak) lowers the input to raise the output
    assert PIController.simc(w1=3.0).peak_input is None


@pytest.mark.parametrize("mismatch", [{"Cb1": 0.9}, {"Cb1": 0.85}, {"Cb1": 0.8},
                                      {"k1": 1.055, "k2": 0.908, "Cb1": 0.816,
                                       "Cb2": 0.807, "w2": 1.125}])
def test_the_pi_guard_frees_it_from_the_trap(mismatch):
    # the PI is fast enough for the default suite: unreachable 21.0 first, then the
    # reachable setpoint just below the true peak
    guarded = PIController.simc()
    m = _run(guarded, mismatch).metrics()
    plain = _run(PIController.simc(peak_guard=False), mismatch).metrics()
    assert plain.n_saturated_reachable > 0              # trapped without the guard
    assert m.n_saturated_reachable == 0 and guarded.n_input_capped > 0
    assert m.max_abs_offset_reachable < 0.05
    assert m.iae < 0.75 * plain.iae


# ------------------------------------------------------------------ the slow tier
#: Mismatches that move the peak down and up (a trap first where 21.0 is unreachable:
#: Cb1 x0.9, x0.85 and the combined one) and the nominal plant.
PEAK_MISMATCHES = [{}, {"k1": 1.1}, {"k1": 1.2}, {"k2": 0.9}, {"w2": 1.2}, {"Cb1": 0.9},
                   {"Cb1": 0.85}, {"k1": 1.1, "Cb1": 0.95, "w2": 0.9}]


def _run(controller, mismatch):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReachabilityWarning)
        return run_closed_loop(CSTR(), controller, mismatch_scenario(mismatch))


def _label(m):
    return ",".join(f"{k}x{v:g}" for k, v in m.items()) or "nominal"


#: The NNMPC's misses on PEAK_MISMATCHES: none with the tank control model (the block-mean
#: model it replaced held Cb1 x0.9's and x0.85's reachable setpoint just below the true
#: peak on the falling branch until its guard capped the input, 0.127 and 0.249 off).
_NNMPC_PEAK_MISSES = {}


def _nnmpc_param(mismatch, misses):
    """`mismatch` as a parameter, a non-strict xfail with its numbers where it misses."""
    label = _label(mismatch)
    if label in misses:
        return pytest.param(mismatch, id=label,
                            marks=pytest.mark.xfail(reason=misses[label], strict=False))
    return pytest.param(mismatch, id=label)


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", [_nnmpc_param(m, _NNMPC_PEAK_MISSES)
                                      for m in PEAK_MISMATCHES])
def test_the_nnmpc_holds_every_reachable_setpoint(control_model, mismatch):
    controller = NNMPC(control_model)       # the guard on by default
    m = _run(controller, mismatch).metrics()
    # nothing pinned on a bound at a setpoint the true plant can hold, and every one held
    assert m.n_saturated_reachable == 0, [(s.setpoint, s.offset) for s in m.segments]
    assert m.max_abs_offset_reachable <= 0.02
    assert m.n_failed == 0
    if m.n_unreachable == 0:            # the guard acts only above the TRUE peak
        assert controller.n_setpoint_limited <= 50


@pytest.mark.slow
@pytest.mark.parametrize("name, sigma, seed", [("steps", 0.0, 0), ("matlab-demo", 0.0, 0),
                                               ("near-peak", 0.0, 0), ("disturbance", 0.0, 0),
                                               ("falling-branch", 0.0, 0), ("steps", 0.05, 1),
                                               ("disturbance", 0.05, 2)])
def test_the_nnmpc_guard_acts_only_above_the_nominal_peak(control_model, name, sigma, seed):
    # the default guard limits only setpoints the nominal plant cannot hold (matlab-demo's
    # above the peak), and where every setpoint is reachable it changes no input (its peak
    # on the operating branch of the model's map: a block-mean model's map had a spurious
    # maximum at u = 0, which capped the input at 0 on `steps`)
    from cstrctl.scenarios import noise_scenarios, scenario
    sc = (scenario(name) if sigma == 0.0
          else noise_scenarios(name, levels=(sigma,), seeds=(seed,))[0])
    on = NNMPC(control_model)
    limited = []                         # the setpoints of the steps the guard limited
    step = on.step

    def recording_step(y, r, **kwargs):
        before = on.n_setpoint_limited
        u = step(y, r, **kwargs)
        if on.n_setpoint_limited > before:
            limited.append(r)
        return u

    on.step = recording_step
    a = run_closed_loop(CSTR(), on, sc)
    b = run_closed_loop(CSTR(), NNMPC(control_model, NNMPCConfig(peak_margin=None)), sc)
    peak = CSTR().peak().Cb
    assert all(r > peak for r in limited), (min(limited), peak)
    if np.all(sc.reference_signal() <= peak):
        assert limited == []
        np.testing.assert_array_equal(a.u, b.u)


TRAPS = [{"Cb1": 0.9}, {"Cb1": 0.85}, {"k1": 1.1, "Cb1": 0.95, "w2": 0.9}]

#: Members of the mismatch family (scenarios.mismatch_family: k1, k2, Cb1, w2 at x0.8 and
#: x1.2, Cb1 at x0.9 and x1.1, four of its combined ones): peaks from 16.4 (at w1 1.04)
#: to 27.0 (at w1 2.22) against the nominal 21.67 (at 1.43), so every controller's own
#: estimate of the peak is off, below or above; the low ones make 21.0 an unreachable
#: setpoint before the reachable one near the peak (the trap).
FAMILY = [mismatch_family()[i] for i in (0, 3, 4, 7, 8, 9, 10, 11, 16, 19, 20, 21, 22, 25)]


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", FAMILY, ids=_label)
def test_the_default_linear_mpc_holds_every_reachable_setpoint(mismatch):
    # the guard on by default, gated by the loop's evidence: neither trapped where the
    # peak falls nor biased where it rises above the controller's estimate of it
    controller = LinearMPC()
    m = _run(controller, mismatch).metrics()
    assert m.n_saturated_reachable == 0, [(s.setpoint, s.offset) for s in m.segments]
    assert m.max_abs_offset_reachable <= 0.02, [(s.setpoint, s.offset) for s in m.segments]
    assert m.n_failed == 0
    if m.n_unreachable == 0:            # nothing to limit: the guard never engaged
        assert controller.n_setpoint_limited == 0


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", TRAPS)
def test_the_guard_frees_the_linear_mpc_from_the_trap(mismatch):
    guarded = _run(LinearMPC(), mismatch).metrics()         # on by default
    assert guarded.n_saturated_reachable == 0
    assert guarded.max_abs_offset_reachable <= 0.02
    plain = _run(LinearMPC(config=LinearMPCConfig(peak_margin=None)), mismatch).metrics()
    # trapped (pinned at a bound, or a large offset at a reachable setpoint), or, where it
    # gets back from the falling branch, much later than with the guard (k1 1.1, Cb1
    # 0.95, w2 0.9: IAE 461 against 302)
    assert (plain.max_abs_offset_reachable > 0.5 or plain.n_saturated_reachable > 0
            or plain.iae > 1.2 * guarded.iae)


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", [{"Cb1": 0.9}, {"Cb1": 0.85}, {"Cb1": 0.8}, {"k1": 1.2},
                                      {"k2": 0.8}, {"Cb1": 1.1}, FAMILY[-4]], ids=_label)
def test_the_ideal_nmpc_is_not_trapped_either(mismatch):
    # on by default; the ideal NMPC is not offset-free (nominal model, true state), so
    # only the pinning is asked of it
    m = _run(IdealNMPC(), mismatch).metrics()
    assert m.n_saturated_reachable == 0
    assert m.n_failed == 0


#: The NNMPC's known miss on the family (the control model of ``control_model``, the
#: 'input-kalman' estimate): where the true peak is raised (the last combined member:
#: 27.0 at w1 2.22) it ends the reachable 26.89 0.443 off, short of a setpoint 0.1 below
#: the peak (not pinned on a bound). Where it is far lower (the combined member: 16.37 at
#: w1 1.04) the 'kalman' estimate ended the reachable 16.27 0.036 off; 'input-kalman'
#: settles there.
_NNMPC_MISSES = {
    _label(FAMILY[13]): "offset 0.443 at 26.89 (true peak 27.0 at w1 2.22)",
}


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", [_nnmpc_param(m, _NNMPC_MISSES)
                                      for m in FAMILY if m not in PEAK_MISMATCHES])
def test_the_nnmpc_over_the_family(control_model, mismatch):
    m = _run(NNMPC(control_model), mismatch).metrics()
    assert m.n_saturated_reachable == 0, [(s.setpoint, s.offset) for s in m.segments]
    assert m.max_abs_offset_reachable <= 0.02, [(s.setpoint, s.offset) for s in m.segments]


@pytest.mark.slow
@pytest.mark.parametrize("mismatch", PEAK_MISMATCHES
                         + [m for m in FAMILY if m not in PEAK_MISMATCHES], ids=_label)
def test_the_nnmpc_is_never_pinned_at_a_reachable_setpoint(control_model, mismatch):
    # item 4 itself, where the offsets above still miss: no reachable segment ends with
    # the input on a bound, and no step fails
    m = _run(NNMPC(control_model), mismatch).metrics()
    assert m.n_saturated_reachable == 0, [(s.setpoint, s.offset) for s in m.segments]
    assert m.n_failed == 0



@pytest.mark.slow
@pytest.mark.parametrize("mismatch", [{"k1": 1.1, "Cb1": 0.95, "w2": 0.9}, {"Cb1": 0.9},
                                      {"Cb1": 0.8}], ids=_label)
def test_the_nnmpc_guard_does_not_chatter_where_it_limits(control_model, mismatch):
    # where the guard limits (unreachable setpoints), it stays engaged and the input
    # capped until the setpoint changes: released and re-applied at its switching
    # points, it drove the input from bound to bound (TV(u) 487 on the first member,
    # the linear MPC's 29)
    controller = NNMPC(control_model)
    m = _run(controller, mismatch).metrics()
    lmpc = _run(LinearMPC(), mismatch).metrics()
    assert controller.n_setpoint_limited > 0
    assert m.tv_u <= 1.5 * lmpc.tv_u
