"""Metrics that do not flatter: settling with unsettled segments, offsets at reachable
setpoints only, saturated transients apart from a loop pinned at a bound, bad samples."""

import json
import math

import numpy as np
import pytest

from cstrctl._constants import SCENARIOS
from cstrctl.controllers import OpenLoop, PIController
from cstrctl.metrics import closed_loop_metrics
from cstrctl.plant import CSTR
from cstrctl.scenarios import mismatch_label, mismatch_scenario, scenario
from cstrctl.simulation import run_closed_loop

PLANT = CSTR()

# dt = 0.5 s, so "one second before" is two samples back
R = [1.0] * 4 + [3.0] * 4 + [0.0] * 4 + [2.0] * 4
Y = [0.0, 0.5, 0.99, 1.0,          # settles, input interior: scored
     1.0, 1.5, 2.0, 2.5,           # unreachable setpoint: flagged, not scored
     2.0, 1.8, 1.6, 1.4,           # input on its lower bound, error shrinking: transient
     1.5, 1.5, 1.5, 1.5]           # input pinned at the upper bound, error not shrinking
U = [2.0, 1.5, 1.2, 1.0, 4.0, 4.0, 4.0, 4.0, 0.0, 0.0, 0.0, 0.0, 4.0, 4.0, 4.0, 4.0]
REACH = np.array([True] * 4 + [False] * 4 + [True] * 8)


def test_reachable_saturated_and_pinned_segments_by_hand():
    m = closed_loop_metrics(Y, U, R, dt=0.5, u_prev=2.0, u_bounds=(0.0, 4.0),
                            reachable=REACH)
    a, b, c, d = m.segments
    assert (a.reachable, a.saturated, a.scored) == (True, False, True)
    assert (b.reachable, b.saturated, b.scored) == (False, True, False)
    assert (c.reachable, c.saturated, c.scored) == (True, True, False)
    assert (d.reachable, d.saturated, d.scored) == (True, True, True)
    assert c.offset == pytest.approx(-1.4) and d.offset == pytest.approx(0.5)
    assert m.max_abs_offset_reachable == pytest.approx(0.5)    # a and d only
    assert m.max_abs_offset == pytest.approx(1.4)              # every segment, as before
    assert m.n_unreachable == 1 and m.n_saturated_reachable == 2
    # c and d never settle: the old maximum skips them, the honest one does not
    assert m.n_unsettled == 3 and m.n_unsettled_reachable == 2
    assert m.max_settling_time == pytest.approx(a.settling_time)
    assert m.max_settling_time_reachable == math.inf
    # IAE at reachable setpoints: the errors of segments a, c and d by hand, times dt
    errors = [1.0, 0.5, 0.01, 0.0, -2.0, -1.8, -1.6, -1.4, 0.5, 0.5, 0.5, 0.5]
    assert m.iae_reachable == pytest.approx(0.5 * sum(abs(e) for e in errors))
    assert m.iae == pytest.approx(m.iae_reachable + 0.5 * (2.0 + 1.5 + 1.0 + 0.5))
    text = m.summary()
    assert "1 unreachable" in text and "not-scored" in text and "saturated" in text


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_iae_reachable_is_the_iae_of_the_reachable_samples(seed):
    rng = np.random.default_rng(seed)
    n = 50
    y, u, r = rng.normal(size=n), rng.uniform(0, 4, n), np.repeat(rng.normal(size=5), 10)
    reach = np.repeat(rng.random(5) < 0.5, 10)
    m = closed_loop_metrics(y, u, r, dt=0.2, u_prev=1.0, reachable=reach)
    kept = closed_loop_metrics(y[reach], u[reach], r[reach], dt=0.2, u_prev=1.0) \
        if reach.any() else None
    if kept is None:
        assert math.isnan(m.iae_reachable)
    else:
        assert m.iae_reachable == pytest.approx(kept.iae, rel=1e-12)
    assert closed_loop_metrics(y, u, r, dt=0.2, u_prev=1.0).iae_reachable == m.iae


def test_an_unreachable_unsettled_segment_is_flagged_not_scored():
    reach = REACH.copy()
    reach[8:] = False
    m = closed_loop_metrics(Y, U, R, dt=0.5, u_prev=2.0, reachable=reach)
    assert m.n_unreachable == 3 and m.n_unsettled_reachable == 0
    assert m.max_settling_time_reachable == pytest.approx(m.segments[0].settling_time)
    assert m.max_abs_offset_reachable == pytest.approx(abs(m.segments[0].offset))
    nothing = closed_loop_metrics(Y, U, R, dt=0.5, u_prev=2.0,
                                  reachable=np.zeros(16, dtype=bool))
    assert math.isnan(nothing.max_abs_offset_reachable)
    assert math.isnan(nothing.iae_reachable)
    assert math.isnan(nothing.max_settling_time_reachable)
    assert nothing.n_unreachable == 4 and nothing.n_saturated_reachable == 0


def test_without_reachability_every_setpoint_counts():
    m = closed_loop_metrics(Y, U, R, dt=0.5, u_prev=2.0)
    assert m.n_unreachable == 0 and all(s.reachable for s in m.segments)
    assert m.n_unsettled_reachable == m.n_unsettled == 3
    # b ends on the upper bound with its error shrinking: a transient, not an offset
    assert not m.segments[1].scored and m.n_saturated_reachable == 3
    assert m.max_abs_offset_reachable == pytest.approx(0.5)


def test_a_saturated_transient_needs_a_shrinking_error():
    # the same segment end, on a bound: growing or constant error is an offset
    for y_end, scored in [(1.4, False), (1.7, False), (1.8, True), (2.2, True)]:
        y = [2.0, 1.8, 1.7, y_end]
        m = closed_loop_metrics(y, [0.0] * 4, [0.0] * 4, dt=0.5, u_prev=0.0)
        assert m.segments[0].saturated and m.segments[0].scored == scored, y_end
    # OSQP meets a bound to its tolerance: 1e-5 inside still counts as on it
    m = closed_loop_metrics([2.0, 2.0, 2.0], [3.99999] * 3, [1.0] * 3, dt=0.5, u_prev=4.0)
    assert m.segments[0].saturated and m.time_on_bound == 0.0   # old metric unchanged


@pytest.mark.parametrize(("mask", "count", "longest"), [
    ([], 0, 0),
    ([False] * 5, 0, 0),
    ([True, False, True, True, False], 3, 2),
    ([True] * 5, 5, 5),
    ([False, True, True, True, False, True] + [False] * 3 + [True] * 4, 8, 4),
    ([False] * 8 + [True], 1, 1),
])
def test_bad_samples_and_bursts(mask, count, longest):
    n = max(len(mask), 1)
    mask = np.array(mask if mask else [False], dtype=bool)
    m = closed_loop_metrics(np.ones(n), np.ones(n), np.ones(n), dt=1.0, u_prev=1.0,
                            bad_samples=mask, success=~mask)
    assert (m.n_bad_samples, m.longest_bad_burst, m.n_failed) == (count, longest, count)


@pytest.mark.parametrize(("kwargs", "match"), [
    (dict(reachable=[True]), r"`reachable` must be a bool array of shape \(2,\); got bool"),
    (dict(reachable=[1.0, 0.0]), r"`reachable` must be a bool array .* got float64"),
    (dict(bad_samples=[0, 1]), r"`bad_samples` must be a bool array of shape \(2,\)"),
    (dict(bad_samples=np.zeros((2, 1), dtype=bool)), r"of shape \(2, 1\)"),
])
def test_metric_argument_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        closed_loop_metrics([1.0, 1.0], [1.0, 1.0], [1.0, 1.0], dt=0.2, u_prev=1.0,
                            **kwargs)


def test_new_fields_are_json_ready():
    m = closed_loop_metrics(Y, U, R, dt=0.5, u_prev=2.0, reachable=REACH)
    out = json.loads(json.dumps(m.to_dict()))
    assert out["max_settling_time_reachable"] is None       # inf: never settled
    assert out["n_unreachable"] == 1 and out["segments"][2]["scored"] is False


@pytest.mark.parametrize("name", SCENARIOS)
def test_nominal_presets_flag_exactly_the_setpoints_above_the_peak(name):
    res = run_closed_loop(PLANT, OpenLoop(), scenario(name))
    m = res.metrics()
    peak = PLANT.peak().Cb
    assert m.n_unreachable == sum(s.setpoint > peak for s in m.segments)
    assert [s.reachable for s in m.segments] == [s.setpoint <= peak for s in m.segments]
    # the open loop settles nowhere after the first step: it never shows a settling time
    if m.n_unsettled_reachable:
        assert m.max_settling_time_reachable == math.inf


def test_an_unsettled_open_loop_no_longer_looks_settled():
    m = run_closed_loop(PLANT, OpenLoop(), "steps").metrics()
    assert m.n_unsettled == 5
    assert m.max_settling_time == 0.0                  # the old, flattering number
    assert m.max_settling_time_reachable == math.inf


# mismatches where the PI loop stays on the rising branch: it is offset-free at every
# reachable setpoint, and the metrics must say so
PI_MISMATCHES = [{"k1": 1.1}, {"k1": 0.8}, {"k2": 0.9}, {"Cb2": 1.2}, {"w2": 1.2},
                 {"w2": 0.8}]


@pytest.mark.parametrize("mismatch", PI_MISMATCHES, ids=mismatch_label)
def test_pi_is_offset_free_at_reachable_setpoints_under_mismatch(mismatch):
    sc = mismatch_scenario(mismatch)
    res = run_closed_loop(PLANT, PIController.simc(), sc)
    m = res.metrics()
    true = sc.true_plant(PLANT)
    assert m.n_unreachable == sum(s.setpoint > true.peak().Cb for s in m.segments)
    assert m.max_abs_offset_reachable < 0.005
    assert m.n_saturated_reachable == 0 and m.n_unsettled_reachable == 0
    assert m.max_settling_time_reachable < 30.0
    for seg in m.segments:                      # the offsets are r - Cb at the end
        assert seg.offset == pytest.approx(seg.setpoint - res.y[seg.stop - 1], abs=1e-12)


# mismatches that move the peak so far down that the first setpoint (21.0) is out of
# reach: the loop drives w1 to its bound, the level climbs and the plant ends on the
# falling branch, where the loop stays pinned even at the reachable setpoints after it
RUNAWAY_MISMATCHES = [{"Cb1": 0.9}, {"Cb1": 0.85}, {"k1": 1.2, "k2": 0.8}]


@pytest.mark.parametrize("mismatch", RUNAWAY_MISMATCHES, ids=mismatch_label)
def test_a_loop_pinned_on_the_falling_branch_is_scored(mismatch):
    sc = mismatch_scenario(mismatch)
    # without its peak guard (on by default since issue 14 item 4, it frees the PI)
    res = run_closed_loop(PLANT, PIController.simc(peak_guard=False), sc)
    m = res.metrics()
    assert not m.segments[0].reachable
    pinned = [s for s in m.segments if s.reachable and s.saturated and s.scored]
    assert pinned, m.summary()
    assert m.max_abs_offset_reachable > 0.1
    assert m.max_settling_time_reachable == math.inf
    true = sc.true_plant(PLANT)
    for seg in pinned:
        assert res.u[seg.stop - 1] == 4.0
        assert res.h[seg.stop - 1] > true.peak().h         # beyond the peak's level
