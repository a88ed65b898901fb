"""The ``'input-kalman'`` estimate (:class:`InputDisturbanceFilter`) against truth."""

import math

import numpy as np
import pytest

from cstrctl.controllers import NNMPC, NNMPCConfig
from cstrctl.controllers.estimators import (
    MAX_INPUT_OFFSET,
    MIN_INPUT_SENSITIVITY,
    InputDisturbanceFilter,
    ModelKalmanFilter,
    ParallelModelBias,
    bias_estimator,
    random_walk_gains,
    trend_gains,
)


class Linear:
    """``y(k+1) = a y(k) + b u(k) + c`` with the NNMPC's model contract and its Jacobian."""

    dt_, n_output_lags, n_input_lags, input_delay = 0.2, 1, 1, 0

    def __init__(self, a=0.9, b=0.5, c=1.0):
        self.a, self.b, self.c = a, b, c

    def predict_horizon(self, y_past, u_past, u_future):
        n = len(u_future)
        y, yhat, dy = y_past[-1], np.empty(n), np.zeros((n, n))
        for i, u in enumerate(u_future):
            y = self.a * y + self.b * u + self.c
            yhat[i] = y
            dy[i, :i + 1] = self.b * self.a ** np.arange(i, -1, -1)
        return yhat, dy


class Square(Linear):
    """``y(k+1) = a y(k) + b u(k)^2``: its sensitivity depends on the input."""

    def predict_horizon(self, y_past, u_past, u_future):
        n = len(u_future)
        y, yhat, dy = y_past[-1], np.empty(n), np.zeros((n, n))
        for i, u in enumerate(u_future):
            y = self.a * y + self.b * u * u
            yhat[i] = y
            dy[i, :i + 1] = 2.0 * self.b * u_future[:i + 1] * self.a ** np.arange(i, -1, -1)
        return yhat, dy


def _riccati_gain(q, qw, r, n=200_000):
    """The local linear trend's gain by iterating its covariance recursion (no scipy)."""
    A, C = np.array([[1.0, 1.0], [0.0, 1.0]]), np.array([1.0, 0.0])
    P = np.eye(2)
    for _ in range(n):
        K = P @ C / (C @ P @ C + r)
        P_next = A @ (P - np.outer(K, C @ P)) @ A.T + np.diag([q, qw])
        if np.allclose(P_next, P, rtol=1e-14, atol=0.0):
            break
        P = P_next
    return P @ C / (C @ P @ C + r)


@pytest.mark.parametrize("qs, qw, qd, r", [(1e-4, 1e-6, 1e-3, 4e-4), (0.0, 1e-5, 1e-2, 1e-3),
                                           (1e-3, 1e-4, 1e-5, 2.5e-3), (1e-4, 1e-8, 1e-3, 1e-4)])
def test_trend_gains_solve_the_riccati_recursion(qs, qw, qd, r):
    ks, kw, kd = trend_gains(qs, qw, qd, r)
    kc, kw_true = _riccati_gain(qs + qd, qw, r)
    assert ks + kd == pytest.approx(kc, rel=1e-8)
    assert kw == pytest.approx(kw_true, rel=1e-8)
    assert ks * qd == pytest.approx(kd * qs, rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("qs, qd, r", [(1e-4, 1e-3, 4e-4), (0.0, 1e-2, 1e-3)])
def test_trend_gains_without_drift_are_the_random_walk_gains(qs, qd, r):
    ks, kd = random_walk_gains(qs, qd, r)
    assert trend_gains(qs, 0.0, qd, r) == (ks, 0.0, kd)
    # and the scipy path tends to them as the drift's variance vanishes
    np.testing.assert_allclose(trend_gains(qs, 1e-14, qd, r), (ks, 0.0, kd), atol=1e-5)


@pytest.mark.parametrize("seed", [0, 1])
def test_without_drift_gain_it_is_the_kalman_filter(seed):
    rng = np.random.default_rng(seed)
    model = Square(0.8, 0.3)
    ks, kd = random_walk_gains(1e-4, 1e-3, 4e-4)
    inp = InputDisturbanceFilter(model, 1, 1, ks, 0.0, kd)
    kal = ModelKalmanFilter(model, 1, ks, kd)
    u_past = np.ones(1)
    for est in (inp, kal):
        est.reset(1.5)
    for _ in range(50):
        y, u = 1.5 + rng.normal(), rng.uniform(0.0, 4.0)
        for est in (inp, kal):
            est.correct(y)
            est.predict(None, u_past, u)
        assert inp.input_offset == 0.0
        assert inp.bias == kal.bias
        np.testing.assert_array_equal(inp.start(None), kal.start(None))
        np.testing.assert_array_equal(inp.inputs(u_past), u_past)
        u_past[:] = u


def _plant_run(est, model, u, delta, n):
    """Feed `est` the model's output on the inputs `u(k)` plus the disturbance `delta`."""
    y = np.full(1, est.y_model[-1])
    u_past = np.full(1, u(0))
    for k in range(n):
        est.correct(float(y[-1]))
        est.predict(None, u_past, u(k))
        y, _ = model.predict_horizon(y, u_past, np.array([u(k) + delta]))
        u_past[:] = u(k)
    return y[-1]


@pytest.mark.parametrize("delta", [-0.3, 0.2])
def test_a_constant_input_disturbance_leaves_no_offset(delta):
    # open loop at a constant input: the estimate's output matches the plant's
    model = Square(0.9, 0.5)
    gains = trend_gains(1e-4, 1e-5, 1e-3, 4e-4)
    est = bias_estimator("input-kalman", model, 1, gains, n_input_history=1)
    y_ss = 0.5 * 2.0 ** 2 / 0.1
    est.reset(y_ss)
    y = _plant_run(est, model, lambda k: 2.0, delta, 4000)
    est.correct(float(y))
    assert est.y_model[-1] + est.bias == pytest.approx(y, abs=1e-8)


@pytest.mark.parametrize("retention", [0.99, 0.9])
def test_a_decaying_input_disturbance_hands_a_lasting_offset_to_d(retention):
    # d_u decays to 0 at a steady state and d alone explains the plant's offset
    model = Square(0.9, 0.5)
    gains = trend_gains(1e-4, 1e-5, 1e-3, 4e-4)
    est = bias_estimator("input-kalman", model, 1, gains, n_input_history=1,
                         retention=retention)
    est.reset(0.5 * 2.0 ** 2 / 0.1)
    y = _plant_run(est, model, lambda k: 2.0, 0.2, 6000)
    est.correct(float(y))
    assert est.input_offset == pytest.approx(0.0, abs=1e-8)
    assert est.bias == pytest.approx(y - 0.5 * 2.0 ** 2 / 0.1, abs=1e-8)
    assert est.y_model[-1] + est.bias == pytest.approx(y, abs=1e-8)


def test_the_sensitivity_is_floored():
    # at u = 0, Square's one-step sensitivity is 0: the drift is divided by the floor
    model = Square(0.5, 1.0)
    est = InputDisturbanceFilter(model, 1, 1, 0.0, 0.1, 0.5)
    est.reset(0.0)
    est.predict(None, np.zeros(1), 0.0)
    assert est.sensitivity == 0.0
    est.correct(1e-3)
    assert est.input_offset == pytest.approx(0.1 * 1e-3 / MIN_INPUT_SENSITIVITY)


class DelayedLinear(Linear):
    """``y(k+1) = a y(k) + b u(k-1) + c``: an input delay of one sample."""

    input_delay = 1

    def predict_horizon(self, y_past, u_past, u_future):
        n = len(u_future)
        u_all = np.concatenate([u_past[-1:], u_future])   # u(k-1), u(k), ...
        y, yhat, dy = y_past[-1], np.empty(n), np.zeros((n, n))
        for i in range(n):
            y = self.a * y + self.b * u_all[i] + self.c
            yhat[i] = y
            dy[i, :i] = self.b * self.a ** np.arange(i - 1, -1, -1)
        return yhat, dy


@pytest.mark.parametrize("b", [0.5, -0.2])
def test_a_delayed_models_sensitivity_is_that_of_the_first_output_it_moves(b):
    # dy(k+1)/du(k) is 0 for an input delay of one sample: the filter takes dy(k+2)/du(k)
    est = InputDisturbanceFilter(DelayedLinear(0.8, b, 0.0), 1, 1, 0.0, 0.1, 0.5)
    est.reset(0.0)
    est.predict(None, np.zeros(1), 1.0)
    assert est.sensitivity == pytest.approx(b)
    est.correct(est.y_model[-1] + 1e-3)
    assert est.input_offset == pytest.approx(0.1 * 1e-3 / b)


@pytest.mark.parametrize("sensitivity", [-1e-4, -0.3])
def test_a_negative_sensitivity_keeps_its_sign(sensitivity):
    # beyond the peak the gain is negative: d_u moves against the innovation, floored in size
    est = InputDisturbanceFilter(Linear(0.5, sensitivity, 0.0), 1, 1, 0.0, 0.1, 0.5)
    est.reset(0.0)
    est.predict(None, np.zeros(1), 1.0)
    est.correct(est.y_model[-1] + 1e-3)
    b = min(sensitivity, -MIN_INPUT_SENSITIVITY)
    assert est.input_offset == pytest.approx(0.1 * 1e-3 / b)


def test_the_input_disturbance_is_bounded_and_d_takes_the_rest():
    # a model whose output does not depend on its input: d_u stops at its bound and d
    # alone explains the offset
    model = Square(0.5, 0.0)
    est = InputDisturbanceFilter(model, 1, 1, *trend_gains(1e-4, 1e-4, 1e-3, 4e-4))
    est.reset(0.0)
    y = 2.0          # the model stays at 0
    u_past = np.ones(1)
    for _ in range(3000):
        est.correct(y)
        est.predict(None, u_past, 1.0)
    assert est.input_offset == MAX_INPUT_OFFSET
    assert est.bias == pytest.approx(2.0, abs=1e-8)


def test_input_kalman_needs_the_input_history():
    with pytest.raises(ValueError, match="n_input_history"):
        bias_estimator("input-kalman", Linear(), 1, (0.0, 0.1, 0.5))


@pytest.mark.parametrize("time", [None, 5.0])
@pytest.mark.parametrize("delta", [-0.15, 0.1])
def test_the_nnmpc_is_offset_free_on_an_input_disturbance(delta, time):
    # closed loop on the model itself with an input disturbance: the setpoint is reached
    model = Square(0.8, 0.05)
    ctrl = NNMPC(model, NNMPCConfig(bias_correction="input-kalman", peak_margin=None,
                                    input_disturbance_noise=1e-5,
                                    input_disturbance_time=time))
    y = np.array([0.05 * 1.0 / 0.2])
    ctrl.reset(y0=float(y[0]), u0=1.0)
    for _ in range(600):
        u = ctrl.step(float(y[0]), 0.5)
        y, _ = model.predict_horizon(y, None, np.array([u + delta]))
    assert y[0] == pytest.approx(0.5, abs=1e-6)
    if time is None:
        assert ctrl._estimator.input_offset != 0.0


@pytest.mark.parametrize("name, value", [("input_disturbance_noise", -1e-6),
                                         ("input_disturbance_noise", np.nan),
                                         ("input_disturbance_time", 0.0),
                                         ("input_disturbance_time", np.inf)])
def test_the_drift_variance_is_checked(name, value):
    with pytest.raises(ValueError, match=name):
        NNMPCConfig(**{name: value})


# ------------------------------------------------------------- the start at rest
# A plant at rest on u0 with output y0 stays at rest in the model's predictions: the model
# starts at its own steady state on u0 ('parallel', 'kalman': the bias holds the
# steady-state error) or on u0 + d_u ('input-kalman': the input disturbance holds it).

def _estimators(model):
    return [ParallelModelBias(model, 1),
            ModelKalmanFilter(model, 1, *random_walk_gains(1e-4, 1e-3, 4e-4)),
            InputDisturbanceFilter(model, 1, 1, *trend_gains(1e-4, 1e-6, 1e-3, 4e-4))]


def _hold(est, y0, u0, n=60):
    """Run the estimator `n` samples on a plant at rest; return its states."""
    states = []
    for _ in range(n):
        est.correct(y0)
        states.append((est.y_model[-1], est.bias, getattr(est, "input_offset", 0.0)))
        est.predict(np.array([y0]), np.array([u0]), u0)
    return np.array(states)


@pytest.mark.parametrize(("a", "b", "c", "u0", "y0"),
                         [(0.9, 0.5, 1.0, 1.0, 15.2), (0.5, 2.0, 0.0, 0.3, 1.05),
                          (0.95, -0.1, 1.0, 2.0, 15.7)])
def test_output_offset_estimators_start_at_the_models_steady_state(a, b, c, u0, y0):
    model = Linear(a, b, c)
    y_ss = (b * u0 + c) / (1 - a)
    for est in _estimators(model)[:2]:
        est.reset(y0, u0)
        assert est.y_model[-1] == pytest.approx(y_ss, abs=1e-8)
        assert est.bias == pytest.approx(y0 - y_ss, abs=1e-8)
        states = _hold(est, y0, u0)
        np.testing.assert_allclose(states, states[:1].repeat(60, 0), atol=1e-8)


@pytest.mark.parametrize(("a", "b", "c", "u0", "d_u"),
                         [(0.9, 0.5, 1.0, 1.0, 0.2), (0.5, 2.0, 0.0, 0.3, -0.45),
                          (0.95, -0.1, 1.0, 2.0, 0.05)])
def test_input_kalman_starts_with_the_input_offset_of_the_rest(a, b, c, u0, d_u):
    model = Linear(a, b, c)
    y0 = (b * (u0 + d_u) + c) / (1 - a)  # the model's steady state on u0 + d_u
    est = _estimators(model)[2]
    est.reset(y0, u0)
    assert est.input_offset == pytest.approx(d_u, abs=1e-8)
    assert est.bias == pytest.approx(0.0, abs=1e-8)
    assert est.y_model[-1] == pytest.approx(y0, abs=1e-8)
    states = _hold(est, y0, u0)
    np.testing.assert_allclose(states, states[:1].repeat(60, 0), atol=1e-8)


@pytest.mark.parametrize("beyond", [0.3, -0.2])
def test_a_measurement_the_model_cannot_rest_at_starts_the_model_there(beyond):
    # y0 is the model's steady state only beyond MAX_INPUT_OFFSET of u0: the plant is
    # taken not to be at rest (as MATLAB's demo starts), and every estimator starts its
    # model at the measurement with no offsets, as without u0
    model = Linear(0.9, 0.5, 1.0)
    u0 = 1.0
    d_u = math.copysign(MAX_INPUT_OFFSET + abs(beyond), beyond)
    y0 = (0.5 * (u0 + d_u) + 1.0) / 0.1
    for est in _estimators(model):
        est.reset(y0, u0)
        assert est.y_model[-1] == y0 and est.bias == 0.0
        assert getattr(est, "input_offset", 0.0) == 0.0


@pytest.mark.parametrize(("u0", "target"), [(0.1, 0.3), (-0.1, -0.3), (0.9, 0.6)])
def test_input_kalman_takes_the_crossing_nearest_the_input(u0, target):
    # y = a y + b u^2: the steady state b u^2 / (1 - a) is the same at +-u, so the map
    # has two crossings of y0; the nearer one is the branch the plant rests on
    model = Square(0.5, 1.0)
    y0 = target ** 2 / 0.5
    est = _estimators(model)[2]
    est.reset(y0, u0)
    assert est.input_offset == pytest.approx(target - u0, abs=1e-8)


def test_without_the_first_input_the_model_starts_at_the_measurement():
    for est in _estimators(Linear()):
        est.reset(3.0)
        assert est.y_model[-1] == 3.0 and est.bias == 0.0
        assert getattr(est, "input_offset", 0.0) == 0.0


class Patchy(Linear):
    """``y(k+1) = a(u) y(k) + b u(k) + c``, unstable (``a = 1.1``) for ``lo < u < hi``: no
    stable steady state there."""

    def __init__(self, lo, hi, **kwargs):
        super().__init__(**kwargs)
        self.lo, self.hi = lo, hi

    def predict_horizon(self, y_past, u_past, u_future):
        n = len(u_future)
        y, yhat, dy = y_past[-1], np.empty(n), np.zeros((n, n))
        for i, u in enumerate(u_future):
            a = 1.1 if self.lo < u < self.hi else self.a
            y = a * y + self.b * u + self.c
            yhat[i] = y
            dy[i, :i + 1] = self.b * a ** np.arange(i, -1, -1)
        return yhat, dy


@pytest.mark.parametrize(("lo", "hi", "d_u", "found"),
                         [(1.12, 1.18, 0.15, False), (1.12, 1.18, 0.21, True),
                          (1.02, 1.06, 0.12, True), (0.8, 0.9, -0.31, True),
                          (0.66, 0.74, -0.3, False)])
def test_a_hole_in_the_map_brackets_no_crossing(lo, hi, d_u, found):
    # where the model has no stable steady state (lo < u < hi) nothing is bracketed: a
    # crossing inside the hole is none (the model starts at the measurement, no raise),
    # one beyond it is found
    model = Patchy(lo, hi, a=0.9, b=0.5, c=1.0)
    u0 = 1.0
    y0 = (0.5 * (u0 + d_u) + 1.0) / 0.1
    est = _estimators(model)[2]
    est.reset(y0, u0)
    if found:
        assert est.input_offset == pytest.approx(d_u, abs=1e-8)
        assert est.bias == pytest.approx(0.0, abs=1e-8)
    else:
        assert est.input_offset == 0.0
        assert est.y_model[-1] == y0 and est.bias == 0.0


def test_no_stable_steady_state_on_the_first_input():
    # unstable on u0 itself: 'input-kalman' still finds the rest at u0 + d_u, the output
    # offset estimators (which rest the model on u0) start at the measurement
    model = Patchy(0.95, 1.05, a=0.9, b=0.5, c=1.0)
    u0, d_u = 1.0, 0.2
    y0 = (0.5 * (u0 + d_u) + 1.0) / 0.1
    parallel, kalman, input_kalman = _estimators(model)
    for est in (parallel, kalman):
        est.reset(y0, u0)
        assert est.y_model[-1] == y0 and est.bias == 0.0
    input_kalman.reset(y0, u0)
    assert input_kalman.input_offset == pytest.approx(d_u, abs=1e-8)
    unstable = Linear(1.1, 0.5, 1.0)   # nowhere stable: every estimator at the measurement
    for est in _estimators(unstable):
        est.reset(3.0, 1.0)
        assert est.y_model[-1] == 3.0 and est.bias == 0.0
        assert getattr(est, "input_offset", 0.0) == 0.0


@pytest.mark.parametrize("retention", [0.98, 0.9])
def test_a_decaying_input_disturbance_starts_with_the_offset_in_d(retention):
    model = Linear(0.9, 0.5, 1.0)
    u0, y0 = 1.0, 16.0   # the model rests at 15 on u0
    est = InputDisturbanceFilter(model, 1, 1, *trend_gains(1e-4, 1e-6, 1e-3, 4e-4),
                                 retention=retention)
    est.reset(y0, u0)
    assert est.input_offset == 0.0
    assert est.y_model[-1] == pytest.approx(15.0, abs=1e-8)
    assert est.bias == pytest.approx(1.0, abs=1e-8)
    states = _hold(est, y0, u0)
    np.testing.assert_allclose(states, states[:1].repeat(60, 0), atol=1e-8)
