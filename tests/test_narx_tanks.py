"""NARXModel(input_tanks=...): tank filters of the input, a nonlinear input memory.

Against truth: the tank columns equal the recursion written out sample by sample, their
steady state is the input and their time constant the documented one, the plant's
level follows the tank of its own mass balance; the horizon prediction equals the free
run and the k-step prediction and its Jacobian finite differences, the compiled and the
numpy paths agree, and the model file keeps the tanks.
"""

import numpy as np
import pytest

from cstrctl import CSTR
from cstrctl.narx import TANK_PARAMS, NARXModel
from cstrctl.narx._embedding import (
    _check_tanks,
    input_features,
    lag_embed,
    tank_coefficients,
    tank_features,
)
from cstrctl.narx._kernel import (
    _tank_advance,
    _tank_windows,
    horizon_kernel,
    tank_advance_kernel,
    tank_windows_kernel,
)
from cstrctl.testing import assert_gradient_matches_finite_differences

# the small fits stop at their evaluation budget on purpose
pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")

TANKS = ((6.0, 0.5), (15.0, 1.0))
LENGTH = 60


def _tank_record(seed, n_samples=1500):
    """A system whose slow state is a tank (its time constant grows with its level)."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(0.0, 2.0, n_samples // 12 + 1), 12)[:n_samples]
    y = np.zeros(n_samples)
    h = 4.0
    for t in range(1, n_samples):
        h = h + 0.1 * (u[t - 1] + 0.2 - 0.5 * np.sqrt(h))
        y[t] = 0.6 * y[t - 1] + 0.3 * np.tanh(u[t - 1] - np.sqrt(h))
    return u, y


def _explicit(u, tanks, length, nk):
    """The tank outflows written out: one window per target, oldest input first."""
    b, c = tank_coefficients(_check_tanks(tanks, length))
    out = np.full((u.size, b.size), np.nan)
    for t in range(nk + length, u.size):
        window = u[t - nk - length:t - nk]
        for j in range(b.size):
            z = ((window[0] + c[j]) / b[j]) ** 2
            for v in window:
                z = z + (v + c[j]) - b[j] * np.sqrt(max(z, 0.0))
            out[t, j] = b[j] * np.sqrt(max(z, 0.0)) - c[j]
    return out


@pytest.fixture(scope="module")
def tanked():
    u, y = _tank_record(0)
    return NARXModel(1, 1, hidden_layer_size=4, input_tanks=TANKS, tank_length=LENGTH,
                     predict_increment=True, max_nfev=40, random_state=0).fit(u, y, dt=1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize(("tanks", "length", "nk"), [
    (((5.0, 0.1),), 20, 0), (((3.0, 0.0), (40.0, 0.5)), 35, 2), (TANKS, LENGTH, 1)])
def test_tank_columns_are_the_recursion_written_out(seed, tanks, length, nk):
    u = np.random.default_rng(seed).uniform(0.0, 3.0, 150)
    got = tank_features(u, _check_tanks(tanks, length), nk)
    np.testing.assert_allclose(got, _explicit(u, tanks, length, nk), rtol=1e-13,
                               atol=1e-13, equal_nan=True)


@pytest.mark.parametrize("u0", [0.0, 0.3, 1.0, 3.7])
@pytest.mark.parametrize("tanks", [((275.0, 0.1),), ((8.0, 2.0), (50.0, 0.01))])
def test_a_steady_input_is_the_tank_outflow(u0, tanks):
    q = tank_features(np.full(80, u0), _check_tanks(tanks, 30))
    np.testing.assert_allclose(q[30:], u0, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("tau", "c", "q0"), [(275.0, 0.1, 1.0), (275.0, 0.1, 0.2),
                                              (40.0, 0.5, 3.0)])
def test_time_constant_grows_with_the_outflow(tau, c, q0):
    # a small step from the steady state at q0 moves q by delta / tau(q0) in one sample,
    # tau(q) = 2 (q + c) / b**2 = tau_1 (q + c) / (1 + c)
    delta = 1e-6
    u = np.concatenate([np.full(10, q0), [q0 + delta, 0.0]])
    q = tank_features(u, _check_tanks(((tau, c),), 10))
    expected = tau * (q0 + c) / (1.0 + c)
    assert (q[11, 0] - q0) / delta == pytest.approx(1.0 / expected, rel=1e-4)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_plants_level_follows_its_tank(seed):
    # TANK_PARAMS' tank is the plant's mass balance at 0.2 s: its outflow is 0.2 sqrt(h)
    # - w2 of the simulated level to the Euler step's error, once the start is forgotten
    plant = CSTR()
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(0.0, 4.0, 400), 50)  # holds of 10 s, 4000 s
    x = plant.simulate(plant.steady_states(1.0)[0].x, u, 0.2)
    q = tank_features(u, _check_tanks(TANK_PARAMS["input_tanks"], 3000))[:, 0]
    level = 0.2 * np.sqrt(x[:-1, 0]) - 0.1  # x[t] is the state before u[t]
    err = np.abs(q[3000:] - level[3000:])
    assert err.max() < 0.02 * np.abs(level[3000:]).max()


def test_tank_model_structure(tanked):
    assert tanked.n_network_inputs == 2 + len(TANKS)
    assert tanked.max_lag_ == tanked.n_initial_samples == LENGTH
    assert tanked.n_input_history_ == LENGTH
    u, y = _tank_record(1)
    X, _ = lag_embed(u, y, n_output_lags=1, n_input_lags=1, input_tanks=TANKS,
                     tank_length=LENGTH)
    U = input_features(u, 1, 0, tanks=_check_tanks(TANKS, LENGTH))
    np.testing.assert_array_equal(X[:, 1:], U[LENGTH:])


@pytest.mark.parametrize("seed", [0, 1])
def test_the_tank_memory_lowers_the_free_run_error(seed):
    u, y = _tank_record(seed, 3000)
    ut, yt = _tank_record(seed + 10, 1500)
    params = {"n_output_lags": 1, "n_input_lags": 1, "hidden_layer_size": 5,
              "predict_increment": True, "max_nfev": 100, "random_state": 0}
    # the record's tank in samples: b = 0.5 sqrt(0.1), tau_1 = 2 (1 + c) / b**2 = 96
    L = 400
    plain = NARXModel(**params).fit(u[L:], y[L:], dt=1.0)
    tank = NARXModel(**params, input_tanks=((96.0, 0.2),), tank_length=L).fit(u, y, dt=1.0)
    # both scored on the same samples (the tank model's first L are its start)
    e_plain = plain.simulate(ut[L:], yt[L:L + 1]) - yt[L:]
    e_tank = (tank.simulate(ut, yt[:L]) - yt)[L:]
    assert np.sqrt(np.mean(e_tank ** 2)) < 0.5 * np.sqrt(np.mean(e_plain ** 2))


@pytest.mark.parametrize("N", [1, 7, 25])
@pytest.mark.parametrize("k", [300, 901])
def test_tank_predict_horizon_matches_simulation_and_finite_differences(tanked, N, k):
    u, y = _tank_record(2)
    y_past, u_past = y[:k + 1], u[:k]
    u_future = u[k:k + N] + 0.1
    yhat, D = tanked.predict_horizon(y_past, u_past, u_future)
    m = tanked.max_lag_
    u_all = np.concatenate([u_past, u_future, [0.0]])
    sim = tanked.simulate(u_all[k + 1 - m:], y_past[-m:])
    np.testing.assert_allclose(yhat, sim[m:m + N], rtol=1e-12, atol=1e-12)
    assert_gradient_matches_finite_differences(
        lambda v: tanked.predict_horizon(y_past, u_past, v)[0], u_future, D, step=1e-6,
        rtol=1e-6, atol=1e-9)
    assert np.all(D[np.triu_indices(N, k=1)] == 0.0)
    assert np.any(D[np.tril_indices(N, k=-1)] != 0.0) or N == 1


@pytest.mark.parametrize("nk", [0, 2])
def test_tank_horizon_with_an_input_delay_matches_finite_differences(nk):
    u, y = _tank_record(3)
    model = NARXModel(2, 2, nk, hidden_layer_size=3, input_tanks=TANKS, tank_length=50,
                      input_blocks=(2, 5), max_nfev=20, random_state=1).fit(u, y, dt=1.0)
    k, N = 600, 9
    y_past, u_past, u_future = y[:k + 1], u[:k], u[k:k + N] * 0.8 + 0.2
    yhat, D = model.predict_horizon(y_past, u_past, u_future)
    u_all = np.concatenate([u_past, u_future, [0.0]])
    y_all = np.concatenate([y_past, np.zeros(N)])  # the outputs predicted are not read
    yk = [model.predict_k_step(u_all, y_all, i + 1)[k + 1 + i] for i in range(N)]
    np.testing.assert_allclose(yhat, yk, rtol=1e-12, atol=1e-12)
    assert_gradient_matches_finite_differences(
        lambda v: model.predict_horizon(y_past, u_past, v)[0], u_future, D, step=1e-6,
        rtol=1e-6, atol=1e-9)
    assert np.all(D[np.triu_indices(N, k=1 - nk)] == 0.0)


def test_tank_compiled_and_numpy_paths_agree(tanked):
    if horizon_kernel() is None:
        pytest.skip("numba is not installed: only the numpy recursion runs")
    u, y = _tank_record(3)
    for k in (250, 777):
        context = tanked.prepare_horizon(y[:k + 1], u[:k], 9)
        plan = u[k:k + 9] * 0.9
        a, da = context.predict(plan)
        b, db = context._predict_numpy(plan)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(da, db, rtol=1e-10, atol=1e-13)
        # the past part: the compiled loops are their interpreted source
        tb, tc = tank_coefficients(_check_tanks(TANKS, LENGTH))
        u_ext = np.ascontiguousarray(u[k - LENGTH:k])
        np.testing.assert_array_equal(tank_windows_kernel()(u_ext, 1, 10, LENGTH, tb, tc),
                                      _tank_windows(u_ext, 1, 10, LENGTH, tb, tc))
        S = _tank_windows(u_ext, 1, 10, LENGTH, tb, tc)
        for first_open in (0, 3):
            np.testing.assert_array_equal(
                tank_advance_kernel()(S, 0.7, first_open, tb, tc),
                _tank_advance(S, 0.7, first_open, tb, tc))


def _tanks_row_by_row(context, u_future):
    """The numpy path's tank recursion before its rows advanced together: one row at a
    time, one planned input at a time."""
    c = context._cache
    tb, tc, nk = c["tb"], c["tc"], c["nk"]
    N, nt = context.n_future, tb.size
    Q, dQ = np.zeros((N, nt)), np.zeros((N, nt, N))
    for i in range(N):
        z = context.S_tank[i].copy()
        dz = np.zeros((nt, N))
        for j in range(i - nk + 1):
            pos = z > 0.0
            g = np.where(pos, 1.0 - tb / (2.0 * np.sqrt(np.where(pos, z, 1.0))), 1.0)
            dz[:, :j] *= g[:, None]
            dz[:, j] = 1.0
            z = z + ((u_future[j] + tc) - tb * np.sqrt(np.maximum(z, 0.0)))
        r = np.sqrt(np.maximum(z, 0.0))
        Q[i] = tb * r - tc
        pos = z > 0.0
        dQ[i] = np.where(pos, tb / (2.0 * np.where(pos, r, 1.0)), 0.0)[:, None] * dz
    return Q, dQ


@pytest.mark.parametrize("nk", [0, 2])
@pytest.mark.parametrize("N", [1, 3, 9])
def test_tank_numpy_rows_advancing_together_equal_the_row_loop(nk, N):
    u, y = _tank_record(7)
    model = NARXModel(1, 1, nk, hidden_layer_size=3, input_tanks=TANKS, tank_length=50,
                      max_nfev=5, random_state=0).fit(u, y, dt=1.0)
    rng = np.random.default_rng(N)
    for k, empty in ((200, False), (900, False), (900, True)):
        context = model.prepare_horizon(y[:k + 1], u[:k], N)
        if empty:  # tanks at and near empty: the derivative's branches at z <= 0
            context.S_tank = np.where(rng.random(context.S_tank.shape) < 0.5, 0.0, 1e-3)
        plan = rng.choice([0.0, 0.3, 2.0], N)
        got, expected = context._tanks_numpy(plan), _tanks_row_by_row(context, plan)
        np.testing.assert_array_equal(got[0], expected[0])
        np.testing.assert_array_equal(got[1], expected[1])


@pytest.mark.parametrize(("a", "b"), [(1, 8), (5, 6), (1, LENGTH), (30, 45)])
def test_tank_numpy_windows_equal_the_kernel_source(tanked, monkeypatch, a, b):
    from cstrctl.narx import _horizon
    u, _ = _tank_record(4)
    tb, tc = tank_coefficients(_check_tanks(TANKS, LENGTH))
    u_ext = np.ascontiguousarray(u[500 - LENGTH:500])
    compiled = _horizon._tank_windows(u_ext, a, b, LENGTH, tb, tc)
    monkeypatch.setattr(_horizon, "tank_windows_kernel", lambda: None)
    numpy = _horizon._tank_windows(u_ext, a, b, LENGTH, tb, tc)
    source = _tank_windows(u_ext, a, b, LENGTH, tb, tc)
    np.testing.assert_array_equal(numpy, source)
    np.testing.assert_array_equal(compiled, source)


def test_tank_save_load_round_trip_is_exact(tmp_path, tanked):
    u, y = _tank_record(5)
    path = tmp_path / "tanked.npz"
    tanked.save(path)
    loaded = NARXModel.load(path)
    assert loaded.input_tanks == TANKS
    assert loaded.tank_length == LENGTH
    assert loaded.n_input_history_ == tanked.n_input_history_
    assert loaded.max_lag_ == tanked.max_lag_
    m = tanked.max_lag_
    np.testing.assert_array_equal(loaded.simulate(u, y[:m]), tanked.simulate(u, y[:m]))
    a = tanked.predict_horizon(y[:700], u[:699], u[699:706])
    b = loaded.predict_horizon(y[:700], u[:699], u[699:706])
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize("N", [1, 7, 25])
def test_a_past_part_without_past_inputs_is_the_product_it_replaces(tanked, N):
    # one input lag and no delay: every row's lags are planned inputs, so the past part
    # is computed once; it must equal the per-call product of the general path bit for
    # bit, whatever the history
    from cstrctl.narx import _horizon
    u, y = _tank_record(6)
    for k in (LENGTH + 1, 500, 1200):
        context = tanked.prepare_horizon(y[:k + 1], u[:k], N)
        cache = tanked.__dict__["_horizon_cache"]
        p = cache["nb"] + cache["nk"]
        assert cache["constant_past"][N] is not None
        Z, C = _horizon._past_part(cache, cache["maps"][N][0], u[k - p:k], p)
        np.testing.assert_array_equal(context.Z_past, Z)
        np.testing.assert_array_equal(context.C_past, C)
        context.Z_past[:] = np.nan  # a context's copy, not the cache's
    assert np.all(np.isfinite(cache["constant_past"][N][0]))


def test_tank_horizon_checks_its_history_and_length(tanked):
    u, y = _tank_record(0)
    with pytest.raises(ValueError, match=f"n_input_history_ = {LENGTH}"):
        tanked.predict_horizon(y[:10], u[:LENGTH - 1], u[:7])
    with pytest.raises(ValueError, match=f"at most input_delay \\+ tank_length - 1 = "
                                         f"{LENGTH - 1}"):
        tanked.predict_horizon(y[:10], u[:LENGTH], u[:LENGTH])


_u = np.repeat(np.random.default_rng(0).uniform(0, 1, 50), 6)
_y = np.convolve(_u, [0.0, 0.5, 0.3])[:_u.size]


@pytest.mark.parametrize(("params", "error", "match"), [
    ({"input_tanks": ()}, ValueError, "`input_tanks` must be None or a non-empty"),
    ({"input_tanks": "ab"}, ValueError, "`input_tanks` must be None or a non-empty"),
    ({"input_tanks": (5.0, 0.1)}, ValueError, "`input_tanks` must be None or a non-empty"),
    ({"input_tanks": ((5.0, 0.1, 2),)}, ValueError, "`input_tanks` must be None or a"),
    ({"input_tanks": ((-5.0, 0.1),)}, ValueError, "`input_tanks tau_1` must be"),
    ({"input_tanks": ((5.0, -0.1),)}, ValueError, "offset c must be a finite number >= 0"),
    ({"input_tanks": ((5.0, "x"),)}, ValueError, "offset c must be a finite number >= 0"),
    ({"input_tanks": ((2.0, 0.1),), "tank_length": 1}, ValueError, "`tank_length` must be"),
    ({"input_tanks": ((2.0, 0.1),), "tank_length": 2.5}, TypeError, "`tank_length` must be"),
    ({"input_tanks": ((2000.0, 0.1),)}, ValueError, "the default `tank_length`"),
    ({"input_tanks": ((2.0, 0.1),), "tank_length": 9_999, "input_delay": 2}, ValueError,
     "the input history"),
    ({"output_floor": "x"}, ValueError, "`output_floor` must be None or a finite number"),
    ({"output_floor": float("nan")}, ValueError, "`output_floor` must be None or a finite"),
    ({"output_floor": 1.0, "loss": "k_step"}, ValueError, "`output_floor` weighs the"),
])
def test_bad_tank_parameters_raise(params, error, match):
    with pytest.raises(error, match=match):
        NARXModel(**params).fit(_u, _y, dt=1.0)


@pytest.mark.parametrize("floor", [-1.0, 0.2, 0.5])
def test_output_floor_leaves_the_rows_below_out(floor):
    model = NARXModel(1, 1, output_floor=floor, focus_region=(0.5, 0.0), focus_weight=3.0)
    rows = np.arange(1, _u.size)
    w = model._row_weights(_u, _y, rows)
    below = _y[rows - 1] < floor
    assert np.all(w[below] == 0.0)
    inside = (_u[rows - 1] >= 0.5) & ~below
    np.testing.assert_array_equal(w[inside], 3.0)
    np.testing.assert_array_equal(w[~inside & ~below], 1.0)


@pytest.mark.parametrize("above", [0.0, 1.0, 1e9])
def test_an_output_floor_above_every_row_is_refused(above):
    # every row weighted 0 would return the untrained network as a "successful" fit
    floor = float(np.max(_y[:-1])) + above + 1e-9
    with pytest.raises(ValueError, match=r"`output_floor` = .* leaves no training row"):
        NARXModel(1, 1, hidden_layer_size=3, solver="normal", output_floor=floor,
                  max_nfev=5).fit(_u, _y, dt=1.0)


@pytest.mark.parametrize("seed", [0, 1])
def test_output_floor_is_the_lm_fit_with_those_rows_weighted_zero(seed):
    # the model's rows below the floor (by their newest output) get weight 0 in its LM
    u, y = _tank_record(seed, 600)
    floor = float(np.quantile(y, 0.2))
    params = {"n_output_lags": 1, "n_input_lags": 1, "hidden_layer_size": 3,
              "max_nfev": 30, "init_max_iter": 50, "solver": "normal",
              "random_state": 0}
    model = NARXModel(**params, output_floor=floor).fit(u, y, dt=1.0)
    X, t = lag_embed(u, y, n_output_lags=1, n_input_lags=1)
    keep = X[:, 0] >= floor
    reg = NARXModel(**params)._make_regressor(early_stopping=False)
    w = np.where(keep, 1.0, 0.0)
    reg._fit(X, t, w)
    np.testing.assert_allclose(model.regressor_.optimize_result_.x,
                               reg.optimize_result_.x, rtol=1e-10, atol=1e-12)


def test_tank_preset_is_a_valid_one_step_recipe():
    model = NARXModel(**TANK_PARAMS)
    assert model.n_initial_samples == TANK_PARAMS["tank_length"] == 3000
    assert model.n_network_inputs == 3
    b, c = tank_coefficients(_check_tanks(TANK_PARAMS["input_tanks"], 3000))
    # the plant's outflow coefficient 0.2 and w2 = 0.1 at 0.2 s: b = 0.2 sqrt(0.2)
    np.testing.assert_allclose(b, 0.2 * np.sqrt(0.2), rtol=1e-12)
    np.testing.assert_allclose(c, 0.1)
