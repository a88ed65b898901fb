"""The NNMPC's estimate: from the solve's context, and from a plant at rest.

Two code paths that must agree: an estimate that predicts from the
:class:`~cstrctl.narx.HorizonContext` the NNMPC's solve prepared (its past not prepared
again) and one that predicts from scratch, for every estimator that predicts, models with
and without input delay and tank filters, several seeds and horizons; and the NNMPC's
closed loop with the context reused equals the loop without it. A plant at rest on its
setpoint stays at rest under the NNMPC, whatever its model's steady-state error (the
estimators start the model at rest, tests/test_estimators_input.py).
"""


import numpy as np
import pytest

from cstrctl import CSTR
from cstrctl.controllers import NNMPC, NNMPCConfig
from cstrctl.controllers.estimators import bias_estimator, random_walk_gains, trend_gains
from cstrctl.narx import NARXModel
from cstrctl.narx._steady import model_steady_state_map
from cstrctl.simulation import run_closed_loop, scenario

pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")

MODES = ("one-step", "parallel", "kalman", "input-kalman")


def _model(record, seed, delay, tanks):
    """A small NARX model of a tank-like plant (about a second to fit)."""
    u, y = record(seed, 200)
    extra = {"input_tanks": ((50.0, 0.1),), "tank_length": 300} if tanks else {}
    return NARXModel(2, 2, input_delay=delay, hidden_layer_size=4, max_nfev=20,
                     random_state=seed, **extra).fit(u, y, dt=0.2)


def _estimator(mode, model):
    gains = (trend_gains(1e-4, 1e-6, 1e-3, 4e-4) if mode == "input-kalman"
             else random_walk_gains(1e-4, 1e-3, 4e-4))
    return bias_estimator(mode, model, model.n_output_lags, gains,
                          n_input_history=model.n_input_history_)


def _state(est):
    return [np.copy(getattr(est, name, None)) for name in
            ("bias", "y_next", "y_model", "input_offset", "sensitivity")]


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize(("seed", "delay", "tanks", "horizon"),
                         [(0, 0, False, 7), (1, 1, False, 2), (2, 0, True, 7),
                          (3, 1, True, 5)])
def test_an_estimate_from_the_solve_context_equals_one_from_scratch(
        tank_like_record, mode, seed, delay, tanks, horizon):
    model = _model(tank_like_record, seed, delay, tanks)
    rng = np.random.default_rng(10 + seed)
    with_context, from_scratch = _estimator(mode, model), _estimator(mode, model)
    # the plant at rest on u0 = 1 where the model rests on 1.2: 'input-kalman' starts
    # with d_u = 0.2 in its input history, the others with the offset in d (the models
    # without tanks have no stable steady state there: they start at the measurement)
    y0 = float(model_steady_state_map(model, np.array([1.2]), 20.5)[0])
    rests = np.isfinite(y0)
    y0 = y0 if rests else 20.5
    y_past = np.full(model.n_output_lags, y0)
    u_past = np.full(model.n_input_history_, 1.0)
    for est in (with_context, from_scratch):
        est.reset(y0, 1.0)
    assert rests == tanks
    if mode == "input-kalman" and rests:
        assert with_context.input_offset == pytest.approx(0.2, abs=1e-6)
    for _ in range(40):
        y = y0 + rng.normal(0.0, 0.1)
        u = rng.uniform(0.0, 4.0)
        y_past = np.append(y_past[1:], y)
        for est in (with_context, from_scratch):
            est.correct(y)
        context = model.prepare_horizon(with_context.start(y_past),
                                        with_context.inputs(u_past), horizon)
        with_context.predict(y_past, u_past, u, context)
        from_scratch.predict(y_past, u_past, u)
        for a, b in zip(_state(with_context), _state(from_scratch), strict=True):
            np.testing.assert_allclose(a.astype(float), b.astype(float), rtol=1e-12,
                                       atol=1e-12)
        u_past = np.append(u_past[1:], u)


class _PreparedAgain(NNMPC):
    """The NNMPC whose estimate prepares its past again (the path before the reuse)."""

    def _commit(self, u):
        self._step_context = None
        super()._commit(u)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("seed", [0, 3])
def test_the_closed_loop_is_the_same_with_the_context_reused(tank_like_record, mode, seed):
    model = _model(tank_like_record, seed, seed % 2, tanks=seed > 0)
    sc = scenario("steps", n_samples=100, reference=[21.0] * 50 + [20.0] * 50)
    config = NNMPCConfig(bias_correction=mode)
    reused = run_closed_loop(CSTR(), NNMPC(model, config), sc)
    again = run_closed_loop(CSTR(), _PreparedAgain(model, config), sc)
    np.testing.assert_allclose(reused.u, again.u, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(reused.y, again.y, rtol=1e-10, atol=1e-10)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["parallel", "kalman", "input-kalman"])
@pytest.mark.parametrize("u0", [0.4, 0.8, 1.1])  # below the peak guard's band
def test_the_nnmpc_holds_a_plant_at_rest(control_model, mode, u0):
    # the default control model's steady state is off the plant's by up to a few
    # hundredths: started at the measurement, its model drifted there and the NNMPC
    # moved the plant (0.0117 mol/l at u0 = 0.4)
    plant = CSTR()
    rest = plant.steady_states(u0)[0]   # the upper branch (the only one below 3.6)
    sc = scenario("steps", n_samples=300, reference=[rest.Cb] * 300, x0=[rest.h, rest.Cb],
                  u_prev=u0)
    res = run_closed_loop(plant, NNMPC(control_model, NNMPCConfig(bias_correction=mode)), sc)
    assert np.max(np.abs(res.u - u0)) < 1e-6
    assert np.max(np.abs(res.y - rest.Cb)) < 1e-7
    assert res.n_failed == 0
