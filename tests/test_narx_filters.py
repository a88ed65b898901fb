"""NARXModel(input_filters=...): low-pass filters of the input as a linear input memory.

Against truth: the filtered columns equal the explicit weighted sums of the raw inputs,
the horizon prediction equals the free run and its Jacobian finite differences, the
compiled and the numpy recursions agree, and the model file keeps the filters.
"""

import numpy as np
import pytest

from cstrctl.data import IODataset
from cstrctl.narx import NARXModel, lag_embed
from cstrctl.narx._embedding import (
    _check_filters,
    block_matrix,
    filter_weights,
    input_features,
)
from cstrctl.narx._kernel import horizon_kernel
from cstrctl.narx._rollout import rollout
from cstrctl.testing import assert_gradient_matches_finite_differences

# the small fits stop at their evaluation budget on purpose
pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")


def _slow_record(seed, n_samples=1500):
    """A stable system whose output needs a slow input memory (a 20-sample low-pass)."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1.0, 1.0, n_samples // 10 + 1), 10)[:n_samples]
    y = np.zeros(n_samples)
    x = 0.0
    for t in range(1, n_samples):
        x = 0.95 * x + 0.05 * u[t - 1]
        y[t] = 0.6 * y[t - 1] + 0.3 * np.tanh(u[t - 1] + 2.0 * x)
    return IODataset(u=u, y=y, dt=0.5)


@pytest.mark.parametrize(("taus", "length"), [((3.0,), 10), ((2.0, 7.5), 25),
                                              ((50.0, 1.0, 10.0), 40)])
def test_filter_weights_are_normalised_exponentials(taus, length):
    W = filter_weights(_check_filters(taus, length))
    assert W.shape == (length, len(taus))
    np.testing.assert_allclose(W.sum(axis=0), 1.0, rtol=1e-13)
    for j, tau in enumerate(taus):
        np.testing.assert_allclose(W[1:, j] / W[:-1, j], np.exp(-1.0 / tau), rtol=1e-12)


def test_default_filter_length_is_three_time_constants():
    assert _check_filters((4.0, 10.2))[1] == 31
    assert _check_filters(None, 50) is None  # the length is ignored without filters


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize(("nb", "nk", "blocks", "taus", "length"), [
    (2, 0, None, (3.0,), 12),
    (1, 2, (2, 4), (2.0, 6.0), 9),      # filters shorter than the blocks' span
    (3, 1, ((1, 2), (1, 3)), (5.0,), 30),
])
def test_filter_columns_are_the_weighted_input_sums(seed, nb, nk, blocks, taus, length):
    rng = np.random.default_rng(seed)
    u, y = rng.normal(size=80), rng.normal(size=80)
    X, target = lag_embed(u, y, n_output_lags=2, n_input_lags=nb, input_delay=nk,
                          input_blocks=blocks, input_filters=taus, filter_length=length)
    filters = _check_filters(taus, length)
    W = filter_weights(filters)
    T = block_matrix(nb, blocks, filters)
    span = T.shape[0]
    m = max(2, nk + span)
    assert X.shape == (80 - m, T.shape[1] + 2)
    for i, t in enumerate(range(m, 80)):
        raw = u[t - 1 - nk - np.arange(span)]  # raw lag l = u[t-1-nk-l]
        expected = [raw[:length] @ W[:, j] for j in range(len(taus))]
        np.testing.assert_allclose(X[i, -len(taus):], expected, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(X[i, 2:], raw @ T, rtol=1e-12, atol=1e-13)
    np.testing.assert_array_equal(target, y[m:])
    np.testing.assert_allclose(input_features(u, nb, nk, blocks, filters)[m:], X[:, 2:],
                               rtol=1e-12, atol=1e-13)


@pytest.fixture(scope="module", params=[
    {"n_output_lags": 1, "n_input_lags": 2, "input_filters": (5.0, 20.0),
     "filter_length": 60, "predict_increment": True},
    {"n_output_lags": 2, "n_input_lags": 1, "input_delay": 1, "input_blocks": (2, 5),
     "input_filters": (8.0,), "activation": "logistic"},
], ids=["increment", "delay-blocks"])
def filtered(request):
    data = _slow_record(0)
    return NARXModel(**request.param, hidden_layer_size=4, max_nfev=40, solver="normal",
                     random_state=0).fit(data)


def test_filtered_model_structure(filtered):
    f = filtered._filters()
    span = max(filtered.n_input_lags + sum(n * L for n, L in
                                           ([filtered.input_blocks]
                                            if filtered.input_blocks else [])), f[1])
    assert filtered.n_input_history_ == filtered.input_delay + span
    assert filtered.max_lag_ == max(filtered.n_output_lags, filtered.n_input_history_)
    assert filtered.regressor_.n_features_in_ == filtered.n_network_inputs


def test_initial_samples_from_the_parameters_equal_the_fitted_max_lag(filtered):
    unfitted = NARXModel(**{k: v for k, v in filtered.get_params().items()})
    assert unfitted.n_initial_samples == filtered.max_lag_


def test_filtered_model_learns_the_slow_system():
    data = _slow_record(0)
    model = NARXModel(1, 2, input_filters=(20.0,), filter_length=100, hidden_layer_size=4,
                      predict_increment=True, max_nfev=60, solver="normal",
                      random_state=0).fit(data)
    test = _slow_record(1)
    score = model.score_record(test.u, test.y)
    without = NARXModel(1, 2, hidden_layer_size=4, predict_increment=True, max_nfev=60,
                        solver="normal", random_state=0).fit(data)
    base = without.score_record(test.u, test.y)
    assert score["free_run"] < 0.05
    assert score["free_run"] < 0.5 * base["free_run"]


def test_filtered_multistep_sensitivities_match_finite_differences(filtered):
    data = _slow_record(2)
    u, y = np.ravel(data.u), np.ravel(data.y)
    net = filtered._fitted_net()
    U = input_features(u, filtered.n_input_lags, filtered.input_delay,
                       filtered._blocks(), filtered._filters())
    starts = np.array([filtered.max_lag_ + 3, 700, 1201])
    na = filtered.n_output_lags
    _, S = rollout(net, y, U, starts, 6, na, sensitivities=True)
    eps = 1e-6
    for j in range(0, net.theta.size, 2):
        tp, tm = net.theta.copy(), net.theta.copy()
        tp[j] += eps
        tm[j] -= eps
        fp, _ = rollout(net.with_theta(tp), y, U, starts, 6, na)
        fm, _ = rollout(net.with_theta(tm), y, U, starts, 6, na)
        np.testing.assert_allclose(S[:, :, j], (fp - fm) / (2 * eps), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("loss", ["k_step", "free_run"])
def test_multistep_training_of_a_filtered_model_lowers_its_multistep_error(loss):
    data, test = _slow_record(3), _slow_record(4)
    common = {"n_output_lags": 1, "n_input_lags": 2, "input_filters": (20.0,),
              "filter_length": 100, "hidden_layer_size": 3, "max_nfev": 8,
              "random_state": 0, "solver": "normal"}
    one = NARXModel(**common).fit(data)
    multi = NARXModel(**common, loss=loss, horizon=20, window_stride=5,
                      multistep_max_nfev=30).fit(data)
    assert multi.optimize_result_.n_iter > 0
    k = 20
    assert (multi.score_record(test.u, test.y, k=k)["k_step"]
            < one.score_record(test.u, test.y, k=k)["k_step"])


def test_filtered_model_early_stopped_on_free_run():
    model = NARXModel(1, 2, input_filters=(20.0,), filter_length=100, hidden_layer_size=3,
                      max_nfev=20, early_stopping=True, validation_metric="free_run",
                      n_iter_no_change=3, random_state=0).fit(_slow_record(5))
    res = model.optimize_result_
    assert res.validation_loss.size >= 1
    assert res.validation_loss[res.best_iter] == pytest.approx(res.validation_loss.min())


@pytest.mark.parametrize("N", [7, 25])
@pytest.mark.parametrize("k", [300, 901])
def test_filtered_predict_horizon_matches_simulation_and_finite_differences(filtered, N, k):
    data = _slow_record(2)
    u, y = np.ravel(data.u), np.ravel(data.y)
    model = filtered
    y_past, u_past = y[:k + 1], u[:k]
    u_future = u[k:k + N] + 0.1
    yhat, D = model.predict_horizon(y_past, u_past, u_future)
    m = model.max_lag_
    u_all = np.concatenate([u_past, u_future, [0.0]])
    sim = model.simulate(u_all[k + 1 - m:], y_past[-m:])
    np.testing.assert_allclose(yhat, sim[m:m + N], rtol=1e-12, atol=1e-12)
    assert_gradient_matches_finite_differences(
        lambda v: model.predict_horizon(y_past, u_past, v)[0], u_future, D, step=1e-6,
        rtol=1e-6, atol=1e-9)
    nk = model.input_delay
    assert np.all(D[np.triu_indices(N, k=1 - nk)] == 0.0)


def test_filtered_compiled_and_numpy_recursions_agree(filtered):
    if horizon_kernel() is None:
        pytest.skip("numba is not installed: only the numpy recursion runs")
    data = _slow_record(3)
    u, y = np.ravel(data.u), np.ravel(data.y)
    for k in (250, 777):
        context = filtered.prepare_horizon(y[:k + 1], u[:k], 9)
        plan = u[k:k + 9] * 0.9
        a, da = context.predict(plan)
        b, db = context._predict_numpy(plan)
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-13)
        np.testing.assert_allclose(da, db, rtol=1e-10, atol=1e-13)


def test_filtered_k_step_agrees_with_predict_horizon(filtered):
    data = _slow_record(4)
    u, y = np.ravel(data.u), np.ravel(data.y)
    k = 7
    yk = filtered.predict_k_step(u, y, k)
    for t in (400, 1001, 1499):
        yh, _ = filtered.predict_horizon(y[:t - k + 1], u[:t - k], u[t - k:t])
        assert yk[t] == pytest.approx(yh[-1], rel=1e-12)


def test_filtered_save_load_round_trip_is_exact(tmp_path, filtered):
    data = _slow_record(5)
    u, y = np.ravel(data.u), np.ravel(data.y)
    path = tmp_path / "filtered.npz"
    filtered.save(path)
    loaded = NARXModel.load(path)
    assert loaded.input_filters == tuple(filtered.input_filters)
    assert loaded.filter_length == filtered.filter_length
    assert loaded.n_input_history_ == filtered.n_input_history_
    assert loaded.max_lag_ == filtered.max_lag_
    m = filtered.max_lag_
    np.testing.assert_array_equal(loaded.simulate(u, y[:m]), filtered.simulate(u, y[:m]))
    a = filtered.predict_horizon(y[:700], u[:699], u[699:706])
    b = loaded.predict_horizon(y[:700], u[:699], u[699:706])
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_filtered_predict_horizon_needs_the_filters_history(filtered):
    data = _slow_record(0)
    H = filtered.n_input_history_
    with pytest.raises(ValueError, match=f"n_input_history_ = {H}"):
        filtered.predict_horizon(data.y[:10], data.u[:H - 1], data.u[H:H + 7])


_u = np.repeat(np.random.default_rng(0).uniform(-1, 1, 50), 6)
_y = np.convolve(_u, [0.0, 0.5, 0.3])[:_u.size]


@pytest.mark.parametrize(("params", "error", "match"), [
    ({"input_filters": ()}, ValueError, "`input_filters` must be None or a non-empty"),
    ({"input_filters": "ab"}, ValueError, "`input_filters` must be None or a non-empty"),
    ({"input_filters": (5.0, -1.0)}, ValueError, "`input_filters time constant` must be"),
    ({"input_filters": (5.0, "x")}, TypeError, "`input_filters time constant` must be"),
    ({"input_filters": (2.0,), "filter_length": 0}, ValueError, "`filter_length` must be"),
    ({"input_filters": (2.0,), "filter_length": 2.5}, TypeError, "`filter_length` must be"),
    ({"input_filters": (2.0,), "filter_length": 10_001}, ValueError,
     "`filter_length` must be an integer 1 <= n <= 10000"),
    ({"input_filters": (4000.0,)}, ValueError, "the default `filter_length`"),
    ({"input_filters": (2.0,), "filter_length": 9_999, "input_delay": 2}, ValueError,
     "the input history"),
])
def test_bad_input_filters_raise(params, error, match):
    with pytest.raises(error, match=match):
        NARXModel(**params).fit(_u, _y, dt=1.0)


# ------------------------------------------------------- several initialisations
@pytest.mark.parametrize(("seed", "params"), [
    (0, {"n_output_lags": 1, "n_input_lags": 2, "input_filters": (20.0,),
         "filter_length": 100, "predict_increment": True}),
    (1, {"n_output_lags": 2, "n_input_lags": 2}),
])
def test_n_init_keeps_the_initialisation_with_the_best_free_run(seed, params):
    data = _slow_record(seed, n_samples=800)
    u, y = np.ravel(data.u), np.ravel(data.y)
    common = {**params, "hidden_layer_size": 3, "max_nfev": 15, "solver": "normal"}
    multi = NARXModel(**common, n_init=3, random_state=5).fit(data)
    singles = [NARXModel(**common, random_state=5 + i).fit(data) for i in range(3)]
    m = multi.max_lag_
    # truth: each single model's free run of the (one-segment) training record
    free = [float(np.sqrt(np.mean((s.simulate(u, y[:m])[m:] - y[m:]) ** 2)) / np.std(y[m:]))
            for s in singles]
    np.testing.assert_allclose(multi.init_scores_, free, rtol=1e-12)
    chosen = singles[int(np.argmin(free))]
    np.testing.assert_array_equal(multi.simulate(u, y[:m]), chosen.simulate(u, y[:m]))
    np.testing.assert_array_equal(multi.predict_horizon(y[:400], u[:399], u[399:406])[0],
                                  chosen.predict_horizon(y[:400], u[:399], u[399:406])[0])


def test_n_init_one_is_the_plain_fit():
    data = _slow_record(2, n_samples=600)
    u, y = np.ravel(data.u), np.ravel(data.y)
    a = NARXModel(hidden_layer_size=3, max_nfev=10, random_state=1).fit(data)
    b = NARXModel(hidden_layer_size=3, max_nfev=10, random_state=1, n_init=1).fit(data)
    np.testing.assert_array_equal(a.simulate(u, y[:2]), b.simulate(u, y[:2]))
    assert b.init_scores_.size == 0


@pytest.mark.parametrize(("n_init", "error", "match"), [
    (0, ValueError, "`n_init` must be an integer >= 1"),
    (101, ValueError, "`n_init` must be an integer 1 <= n <= 100"),
    (2.0, TypeError, "`n_init` must be an integer"),
])
def test_bad_n_init_raises(n_init, error, match):
    with pytest.raises(error, match=match):
        NARXModel(n_init=n_init).fit(_u, _y, dt=1.0)
