"""Tests of cstrctl.narx against truth: finite differences, a known NARX system, two code
paths that must agree, exact round trips, and every error path."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from sklearn.exceptions import ConvergenceWarning, NotFittedError

from cstrctl.data import decimate_io
from cstrctl.narx import NARXModel, NARXRegressor, lag_embed, nrmse
from cstrctl.narx import _net as _narx_net
from cstrctl.narx._embedding import input_features
from cstrctl.narx._rollout import rollout

pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")


# ----------------------------------------------------------------------------- fixtures
def _true_system(u, y0=(0.0, 0.0)):
    """A known NARX-form system y(t+1) = f0(y(t), y(t-1), u(t), u(t-1))."""
    y = np.zeros(u.size)
    y[:2] = y0
    for t in range(1, u.size - 1):
        y[t + 1] = (0.6 * y[t] + 0.2 * y[t - 1] + 0.5 * np.tanh(u[t] - 0.3 * y[t])
                    + 0.1 * u[t - 1])
    return y


def _steps(n, seed, hold=8):
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-1.5, 1.5, n // hold + 1), hold)[:n]


@pytest.fixture(scope="module")
def record():
    u = _steps(600, 0)
    return u, _true_system(u)


@pytest.fixture(scope="module")
def fitted(record):
    u, y = record
    return NARXModel(hidden_layer_size=4, random_state=0, max_nfev=60).fit(u, y, dt=0.5)


# ---------------------------------------------------------------------- lag embedding
def test_lag_embed_matches_definition():
    rng = np.random.default_rng(1)
    u, y = rng.normal(size=20), rng.normal(size=20)
    na, nb, nk = 3, 2, 1
    X, target = lag_embed(u, y, n_output_lags=na, n_input_lags=nb, input_delay=nk)
    m = max(na, nb + nk)
    rows = [[y[t - 1], y[t - 2], y[t - 3], u[t - 1 - nk], u[t - 2 - nk]]
            for t in range(m, 20)]
    np.testing.assert_array_equal(X, rows)
    np.testing.assert_array_equal(target, y[m:])
    U = input_features(u, nb, nk)
    np.testing.assert_array_equal(U[m:], X[:, na:])


def test_decimate_io_samples_outputs_and_averages_inputs():
    u = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 5.0, 9.0])
    y = np.arange(7.0)
    um, ym = decimate_io(u, y, 3)
    np.testing.assert_allclose(um, [1.0, 3.0])
    np.testing.assert_array_equal(ym, [0.0, 3.0])


# ----------------------------------------------------------------- analytic Jacobians
@pytest.mark.parametrize("activation", ["tanh", "logistic"])
def test_regressor_jacobians_match_finite_differences(activation):
    rng = np.random.default_rng(2)
    X = rng.normal(size=(80, 3))
    y = np.sin(X[:, 0]) + X[:, 1] * X[:, 2]
    reg = NARXRegressor(3, activation=activation, random_state=0, max_nfev=5).fit(X, y)
    d_inputs, d_params = reg.jacobian(X[:5])
    eps = 1e-6
    for i in range(X.shape[1]):
        Xp, Xm = X[:5].copy(), X[:5].copy()
        Xp[:, i] += eps
        Xm[:, i] -= eps
        fd = (reg.predict(Xp) - reg.predict(Xm)) / (2 * eps)
        np.testing.assert_allclose(d_inputs[:, i], fd, rtol=1e-6, atol=1e-8)
    theta = reg._theta()
    for j in range(theta.size):
        tp, tm = theta.copy(), theta.copy()
        tp[j] += eps
        tm[j] -= eps
        reg._set_weights(tp, 3)
        fp = reg.predict(X[:5])
        reg._set_weights(tm, 3)
        fm = reg.predict(X[:5])
        np.testing.assert_allclose(d_params[:, j], (fp - fm) / (2 * eps), rtol=1e-5,
                                   atol=1e-7)
    reg._set_weights(theta, 3)


@pytest.mark.parametrize(("structure", "nk"), [
    ({}, 0),
    ({"difference_inputs": True, "predict_increment": True}, 0),
    ({"activation": "logistic"}, 1),
])
def test_multistep_sensitivities_match_finite_differences(record, structure, nk):
    u, y = record
    model = NARXModel(hidden_layer_size=3, input_delay=nk, random_state=0, max_nfev=5,
                      **structure).fit(u, y, dt=1.0)
    net = model._fitted_net()
    U = input_features(u, model.n_input_lags, nk)
    starts = np.array([5, 40, 333])
    _, S = rollout(net, y, U, starts, 6, model.n_output_lags, sensitivities=True)
    eps = 1e-6
    for j in range(net.theta.size):
        tp, tm = net.theta.copy(), net.theta.copy()
        tp[j] += eps
        tm[j] -= eps
        fp, _ = rollout(net.with_theta(tp), y, U, starts, 6, model.n_output_lags)
        fm, _ = rollout(net.with_theta(tm), y, U, starts, 6, model.n_output_lags)
        np.testing.assert_allclose(S[:, :, j], (fp - fm) / (2 * eps), rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize(("structure", "nk"), [
    ({}, 0),
    ({"difference_inputs": True, "predict_increment": True}, 0),
    ({"activation": "logistic", "n_input_lags": 3}, 1),
])
def test_predict_horizon_matches_simulation_and_finite_differences(record, structure, nk):
    u, y = record
    model = NARXModel(hidden_layer_size=3, input_delay=nk, random_state=0, max_nfev=10,
                      **structure).fit(u, y, dt=1.0)
    k, N = 100, 7
    y_past, u_past = y[:k + 1], u[:k]
    u_future = u[k:k + N] + 0.1
    yhat, D = model.predict_horizon(y_past, u_past, u_future)
    # the same predictions by free-run simulation from the same past
    u_all = np.concatenate([u_past, u_future, [0.0]])  # last entry unused
    m = model.max_lag_
    sim = model.simulate(u_all[k + 1 - m:], y_past[-m:])
    np.testing.assert_allclose(yhat, sim[m:m + N], rtol=1e-12, atol=1e-12)
    eps = 1e-6
    for j in range(N):
        up, um = u_future.copy(), u_future.copy()
        up[j] += eps
        um[j] -= eps
        fd = (model.predict_horizon(y_past, u_past, up)[0]
              - model.predict_horizon(y_past, u_past, um)[0]) / (2 * eps)
        np.testing.assert_allclose(D[:, j], fd, rtol=1e-6, atol=1e-9)
    # causality: y(k+1+i) depends on u(k+j) only for j <= i - nk
    assert np.all(D[np.triu_indices(N, k=1 - nk)] == 0.0)


def test_k_step_paths_agree(fitted, record):
    u, y = record
    m = fitted.max_lag_
    np.testing.assert_array_equal(fitted.predict_k_step(u, y, 1), fitted.predict_one_step(u, y))
    k = 9
    yk = fitted.predict_k_step(u, y, k)
    np.testing.assert_array_equal(yk[:m + k - 1], y[:m + k - 1])
    for t in (m + k - 1, 200, 599):
        sim = fitted.simulate(u[t - k - m + 1:t + 1], y[t - k - m + 1:t - k + 1])
        assert yk[t] == pytest.approx(sim[-1], rel=1e-12)
    one = fitted.predict_one_step(u, y)
    X, _ = lag_embed(u, y)
    np.testing.assert_allclose(one[m:], fitted.regressor_.predict(X), rtol=1e-13)


# ------------------------------------------------------------------------ recovery
def test_recovers_known_narx_system(fitted):
    u = _steps(400, 7)
    y = _true_system(u)
    scores = fitted.score_record(u, y)
    assert scores["one_step"] < 2e-3
    assert scores["free_run"] < 1e-2
    assert scores["k_step"] < 0.05 * scores["persistence_k_step"]


def test_multistep_training_lowers_the_multistep_error(record):
    u, y = record
    yn = y + np.random.default_rng(3).normal(0, 0.02, y.size)
    common = {"hidden_layer_size": 2, "random_state": 0, "max_nfev": 30}
    one = NARXModel(**common).fit(u, yn, dt=1.0)
    multi = NARXModel(loss="k_step", horizon=10, window_stride=3, multistep_max_nfev=30,
                      **common).fit(u, yn, dt=1.0)
    assert multi.optimize_result_.n_iter > 0
    e_one = one.score_record(u, yn, k=10)["k_step"]
    e_multi = multi.score_record(u, yn, k=10)["k_step"]
    assert e_multi < e_one


def test_free_run_loss_and_early_stopping(record):
    u, y = record
    model = NARXModel(hidden_layer_size=2, random_state=0, max_nfev=20, loss="free_run",
                      horizon=50, multistep_max_nfev=30, early_stopping=True,
                      n_iter_no_change=3).fit(u, y, dt=1.0)
    res = model.optimize_result_
    assert res.validation_loss.size >= 1
    assert res.validation_loss[res.best_iter] == pytest.approx(res.validation_loss.min())
    assert model.n_train_samples_ == 450


def test_sample_time_multiple(record):
    u, y = record
    model = NARXModel(hidden_layer_size=2, sample_time_multiple=2, random_state=0,
                      max_nfev=5).fit(u, y, dt=0.5)
    assert model.dt_ == 1.0
    assert model.data_dt_ == 0.5
    assert model.n_train_samples_ == 300


# ------------------------------------------------------------ determinism, save/load
def test_fit_is_deterministic(record):
    u, y = record
    a = NARXModel(hidden_layer_size=3, random_state=5, max_nfev=20).fit(u, y, dt=1.0)
    b = NARXModel(hidden_layer_size=3, random_state=5, max_nfev=20).fit(u, y, dt=1.0)
    np.testing.assert_array_equal(a.regressor_._theta(), b.regressor_._theta())


@pytest.mark.parametrize("structure", [{}, {"difference_inputs": True,
                                            "predict_increment": True, "input_delay": 1}])
def test_save_load_round_trip_is_exact(tmp_path, record, structure):
    u, y = record
    model = NARXModel(hidden_layer_size=3, random_state=0, max_nfev=10, **structure)
    model.fit(u, y, dt=0.2)
    path = tmp_path / "model.npz"
    model.save(path)
    loaded = NARXModel.load(path)
    assert loaded.get_params() == model.get_params()
    assert (loaded.dt_, loaded.max_lag_) == (model.dt_, model.max_lag_)
    m = model.max_lag_
    np.testing.assert_array_equal(loaded.simulate(u, y[:m]), model.simulate(u, y[:m]))
    np.testing.assert_array_equal(loaded.predict_k_step(u, y, 7), model.predict_k_step(u, y, 7))
    a = model.predict_horizon(y[:10], u[:9], u[9:16])
    b = loaded.predict_horizon(y[:10], u[:9], u[9:16])
    np.testing.assert_array_equal(a[1], b[1])


def _foreign_files(tmp_path, fitted):
    text = tmp_path / "text.npz"
    text.write_text("not a model")
    other = tmp_path / "other.npz"
    np.savez(other, a=np.arange(3))
    good = tmp_path / "good.npz"
    fitted.save(good)
    with np.load(good) as npz:
        arrays = dict(npz)
    meta = json.loads(str(arrays["metadata"]))
    wrong_format = tmp_path / "wrong_format.npz"
    np.savez(wrong_format, **{**arrays, "metadata": np.array(json.dumps(
        {**meta, "format": "something.else"}))})
    wrong_version = tmp_path / "wrong_version.npz"
    np.savez(wrong_version, **{**arrays, "metadata": np.array(json.dumps(
        {**meta, "format_version": 99}))})
    bad_shape = tmp_path / "bad_shape.npz"
    np.savez(bad_shape, **{**arrays, "theta": arrays["theta"][:-1]})
    files = {}
    for name, change in {"zero_x_scale": {"x_scale": 0 * arrays["x_scale"]},
                         "nan_theta": {"theta": np.full_like(arrays["theta"], np.nan)},
                         "nan_y_scale": {"y_scale_": float("nan")},
                         "negative_dt": {"dt_": -meta["dt_"], "data_dt_": -meta["data_dt_"]},
                         "wrong_dt": {"dt_": 2 * meta["dt_"]},
                         "wrong_max_lag": {"max_lag_": 0}}.items():
        files[name] = tmp_path / f"{name}.npz"
        new_meta = {**meta, **{k: v for k, v in change.items() if k in meta}}
        new_arrays = {k: v for k, v in change.items() if k not in meta}
        np.savez(files[name], **{**arrays, **new_arrays,
                                 "metadata": np.array(json.dumps(new_meta))})
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[:100])
    return {"text": text, "other": other, "wrong_format": wrong_format,
            "wrong_version": wrong_version, "bad_shape": bad_shape, "truncated": truncated,
            "missing": tmp_path / "missing.npz", **files}


@pytest.mark.parametrize(("which", "match"), [
    ("text", "not a cstrctl NARX model file"),
    ("other", "no metadata"),
    ("wrong_format", "format 'something.else'"),
    ("wrong_version", "unsupported NARX model format version 99"),
    ("bad_shape", "corrupt content"),
    ("truncated", "not a cstrctl NARX model file"),
    ("missing", "not a cstrctl NARX model file"),
    ("zero_x_scale", r"corrupt content: .*`x_scale` > 0"),
    ("nan_theta", r"corrupt content: `theta`, `x_mean` and `x_scale` must be finite"),
    ("nan_y_scale", r"corrupt content: `y_scale_` must be a finite number > 0; got nan"),
    ("negative_dt", r"corrupt content: `dt_` must be a finite number > 0"),
    ("wrong_dt", r"corrupt content: `dt_` must be sample_time_multiple \* data_dt_"),
    ("wrong_max_lag", r"corrupt content: `max_lag_` must be 2 for these lags; got 0"),
])
def test_load_rejects_foreign_files(tmp_path, fitted, which, match):
    path = _foreign_files(tmp_path, fitted)[which]
    with pytest.raises(ValueError, match=match):
        NARXModel.load(path)


# --------------------------------------------------------------------- bad inputs
_u = np.linspace(0, 1, 50)
_y = np.sin(_u)


@pytest.mark.parametrize(("kwargs", "args", "error", "match"), [
    ({}, (_u[:4], _y[:4]), ValueError, "too few samples"),
    ({"loss": "k_step", "horizon": 60}, (_u, _y), ValueError, "too few samples"),
    ({"n_input_lags": 30, "alpha": 0.0}, (_u, _y), ValueError,
     "at least as many residuals as parameters"),
    ({}, (np.r_[_u[:-1], np.nan], _y), ValueError, "`u` must be finite"),
    ({}, (_u, np.r_[np.nan, _y[1:]]), ValueError, "`y` must be finite"),
    ({}, (_u[:-1], _y), ValueError, "same length"),
    ({}, (np.ones((50, 2)), _y), ValueError, r"`u` must have shape"),
    ({"loss": "simulation"}, (_u, _y), ValueError, "`loss` must be one of"),
    ({"activation": "relu"}, (_u, _y), ValueError, "`activation` must be one of"),
    ({"n_output_lags": 0}, (_u, _y), ValueError, "`n_output_lags` must be an integer >= 1"),
    ({"sample_time_multiple": 1.5}, (_u, _y), TypeError, "`sample_time_multiple`"),
    ({"alpha": -1.0}, (_u, _y), ValueError, "`alpha` must be a finite number >= 0"),
    ({"difference_inputs": "yes"}, (_u, _y), TypeError, "`difference_inputs` must be a bool"),
])
def test_fit_rejects_bad_input(kwargs, args, error, match):
    with pytest.raises(error, match=match):
        NARXModel(**{"hidden_layer_size": 2, "max_nfev": 5, **kwargs}).fit(*args, dt=1.0)


def _bound(name, low, high):
    return rf"`{name}` must be an integer {low} <= n <= {high} \(larger values cannot run"


_HISTORY = r"input history .* must be at most 10000 samples .*; got {}\."


# values that could not run in reasonable time or memory fail in fit, before any work
@pytest.mark.parametrize(("kwargs", "match"), [
    ({"hidden_layer_size": 1001}, _bound("hidden_layer_size", 1, 1000)),
    ({"hidden_layer_size": 10**9}, _bound("hidden_layer_size", 1, 1000)),
    ({"n_output_lags": 10_001}, _bound("n_output_lags", 1, 10000)),
    ({"n_input_lags": 10**9}, _bound("n_input_lags", 1, 10000)),
    ({"input_delay": 10_001}, _bound("input_delay", 0, 10000)),
    ({"input_blocks": (20, 10**6)}, _bound("block_length", 1, 10000)),
    ({"input_blocks": (10**5, 50)}, _bound("n_blocks", 1, 10000)),
    ({"input_blocks": (20, 500)}, _HISTORY.format(10002)),
    ({"input_blocks": ((5000, 1), (1, 5000))}, _HISTORY.format(10002)),
    ({"n_input_lags": 6000, "input_delay": 4001}, _HISTORY.format(10001)),
    ({"horizon": 1001, "loss": "k_step"}, _bound("horizon", 1, 1000)),
    ({"max_nfev": 100_001}, _bound("max_nfev", 0, 100000)),
    ({"multistep_max_nfev": 10**12}, _bound("multistep_max_nfev", 0, 100000)),
    ({"init_max_iter": 100_001}, _bound("init_max_iter", 1, 100000)),
])
def test_fit_rejects_values_too_large_to_run(kwargs, match):
    with pytest.raises(ValueError, match=match):
        NARXModel(**kwargs).fit(_u, _y, dt=1.0)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"hidden_layer_size": 10**9}, _bound("hidden_layer_size", 1, 1000)),
    ({"max_nfev": 10**6}, _bound("max_nfev", 0, 100000)),
    ({"init_max_iter": 10**6}, _bound("init_max_iter", 1, 100000)),
])
def test_regressor_rejects_values_too_large_to_run(kwargs, match):
    with pytest.raises(ValueError, match=match):
        NARXRegressor(**kwargs).fit(np.ones((20, 2)), np.ones(20))


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"n_input_lags": 10_001}, _bound("n_input_lags", 1, 10000)),
    ({"input_blocks": (20, 500)}, _HISTORY.format(10002)),
])
def test_lag_embed_rejects_values_too_large_to_run(kwargs, match):
    with pytest.raises(ValueError, match=match):
        lag_embed(_u, _y, **kwargs)


def test_largest_input_history_is_accepted():
    # 2 + 2 + 9996 = 10000 past inputs: past the bound checks, too long for the record
    with pytest.raises(ValueError, match="too few samples"):
        NARXModel(input_delay=2, input_blocks=(1, 9996)).fit(_u, _y, dt=1.0)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"hidden_sizes": [2, 2000]}, _bound("hidden_sizes", 1, 1000)),
    ({"lag_orders": [(2, 2), (2, 20_000)]}, _bound("n_input_lags", 1, 10000)),
    ({"criterion": "val_two_step"}, "`criterion` must be one of"),
])
def test_sweep_rejects_bad_grids_before_any_fit(kwargs, match):
    from cstrctl.data import IODataset
    from cstrctl.narx import hidden_size_sweep

    data = IODataset(u=_u, y=_y, dt=1.0)
    with pytest.raises(ValueError, match=match):
        hidden_size_sweep(data, data, **kwargs)


def test_fit_needs_dt_with_arrays():
    with pytest.raises(TypeError, match="`dt`"):
        NARXModel().fit(_u, _y)


@pytest.mark.parametrize("call", [
    lambda m: m.predict_one_step(_u, _y),
    lambda m: m.predict_k_step(_u, _y, 3),
    lambda m: m.simulate(_u, _y[:2]),
    lambda m: m.predict_horizon(_y[:2], _u[:2], _u[:7]),
    lambda m: m.save("never-written.npz"),
])
def test_unfitted_model_raises_not_fitted(call):
    with pytest.raises(NotFittedError):
        call(NARXModel())


def test_unfitted_regressor_raises_not_fitted():
    with pytest.raises(NotFittedError):
        NARXRegressor().predict(np.ones((3, 2)))


@pytest.mark.parametrize(("call", "match"), [
    (lambda m: m.simulate(_u, _y[:3]), r"`y_init` must have shape \(2,\)"),
    (lambda m: m.predict_k_step(_u, _y, 0), "`k` must be an integer >= 1"),
    (lambda m: m.predict_one_step(_u[:2], _y[:2]), "longer than max_lag_"),
    (lambda m: m.predict_one_step(_u, _y[:-1]), "same length"),
    (lambda m: m.predict_horizon(_y[:1], _u[:2], _u[:7]), "`y_past` must have at least"),
    (lambda m: m.predict_horizon(_y[:2], _u[:1], _u[:7]), "`u_past` must have at least"),
])
def test_prediction_rejects_bad_input(fitted, call, match):
    with pytest.raises(ValueError, match=match):
        call(fitted)


def test_regressor_warns_when_lm_stops_on_nfev():
    X = np.random.default_rng(0).normal(size=(60, 2))
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        with pytest.raises(ConvergenceWarning, match="did not converge"):
            NARXRegressor(3, max_nfev=2, random_state=0).fit(X, X[:, 0] ** 2)


def test_nrmse_of_perfect_prediction_is_zero():
    assert nrmse(_y, _y) == 0.0
    assert nrmse([1.0, 2.0, 3.0], [1.0, 2.0, 4.0]) == pytest.approx(
        np.sqrt(1 / 3) / np.std([1, 2, 3]))


# ------------------------------------------------------------- sklearn contract
def test_regressor_passes_check_estimator():
    from sklearn.utils.estimator_checks import check_estimator

    results = check_estimator(NARXRegressor(3, random_state=0, max_nfev=30), on_fail=None)
    failed = [r["check_name"] for r in results if r["status"] == "failed"]
    assert failed == []


def test_network_parameter_count():
    assert _narx_net.n_params(4, 7) == 43


def test_segments_are_not_straddled(record):
    from cstrctl.data import IODataset

    u, y = record
    # a restart at 300: glue a second record whose start does not continue the first
    y2 = y.copy()
    y2[300:] = _true_system(u[300:], y0=(1.0, 1.0))
    data = IODataset(u=u, y=y2, dt=1.0, segment_starts=(0, 300))
    one = NARXModel(hidden_layer_size=4, random_state=0, max_nfev=60).fit(data)
    assert one.score_record(u[300:], y2[300:])["free_run"] < 0.02
    multi = NARXModel(hidden_layer_size=2, random_state=0, max_nfev=10, loss="k_step",
                      horizon=5, window_stride=4, multistep_max_nfev=5).fit(data)
    # windows start every 4 samples from max_lag after each segment start and end inside it
    n_windows = 2 * np.arange(2, 300 - 5 + 1, 4).size
    n_weights = 2 * (4 + 1)
    assert multi.optimize_result_.fun.size == n_windows * 5 + n_weights


def test_one_step_early_stopped_on_free_run(record):
    u, y = record
    model = NARXModel(hidden_layer_size=3, random_state=0, max_nfev=30, early_stopping=True,
                      validation_metric="free_run", n_iter_no_change=5).fit(u, y, dt=1.0)
    res = model.optimize_result_
    assert res.validation_loss[res.best_iter] == pytest.approx(res.validation_loss.min())
    # the reported best validation loss is the free-run MSE of the validation block
    m, n_tr = model.max_lag_, model.n_train_samples_
    sim = model.simulate(u[n_tr - m:], y[n_tr - m:n_tr])
    e = (sim[m:] - y[n_tr:]) / model.regressor_.y_scale_
    assert float(np.mean(e * e)) == pytest.approx(res.validation_loss.min(), rel=1e-9)


def test_sweep_table_and_plot(record, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from cstrctl.data import IODataset
    from cstrctl.narx import SweepResult, hidden_size_sweep

    u, y = record
    train = IODataset(u=u[:450], y=y[:450], dt=1.0)
    val = IODataset(u=u[450:], y=y[450:], dt=1.0)
    result = hidden_size_sweep(train, val, hidden_sizes=[1, 3], lag_orders=[(1, 1), (2, 2)],
                               max_nfev=20)
    assert len(result.rows) == 4
    assert result.best["hidden_layer_size"] in (1, 3)
    assert "best by val_one_step" in result.summary()
    assert result.plot().get_xlabel() == "hidden units"
    result.save(tmp_path / "sweep.json")
    assert SweepResult.load(tmp_path / "sweep.json").rows == result.rows


def test_cli_fit_prints_summary_and_writes_a_model(tmp_path, record, capsys):
    from cstrctl.cli import main
    from cstrctl.data import IODataset

    u, y = record
    IODataset(u=u, y=y, dt=1.0).save(tmp_path / "train.npz")
    out = tmp_path / "model.npz"
    assert main(["fit", "--data", str(tmp_path / "train.npz"), "--out", str(out),
                 "--hidden", "2", "--test", str(tmp_path / "train.npz")]) == 0
    text = capsys.readouterr().out
    assert "one-step" in text and "free run" in text and "persist 7" in text
    assert NARXModel.load(out).hidden_layer_size == 2


def test_normal_equation_solver_agrees_with_minpack():
    rng = np.random.default_rng(4)
    X = rng.uniform(-1, 1, (300, 2))
    y = np.tanh(1.5 * X[:, 0]) - 0.5 * X[:, 1] ** 2
    a = NARXRegressor(3, random_state=0, max_nfev=400, solver="minpack").fit(X, y)
    b = NARXRegressor(3, random_state=0, max_nfev=400, solver="normal").fit(X, y)
    # same data, same start: both reach a fit of the same quality
    ea = np.sqrt(np.mean((a.predict(X) - y) ** 2))
    eb = np.sqrt(np.mean((b.predict(X) - y) ** 2))
    assert eb == pytest.approx(ea, rel=0.2, abs=1e-4)
    assert b.optimize_result_.nfev <= 400


def test_presets_use_their_parameters(record):
    from cstrctl.data import IODataset
    from cstrctl.narx import BEST_PARAMS, PAPER_PARAMS, fit_best_model, fit_paper_model

    u, y = record
    data = IODataset(u=u, y=y, dt=0.2)
    paper = fit_paper_model(data, max_nfev=5)
    assert {k: paper.get_params()[k] for k in PAPER_PARAMS if k != "max_nfev"} == {
        k: v for k, v in PAPER_PARAMS.items() if k != "max_nfev"}
    long = IODataset(u=np.tile(u, 30), y=np.tile(y, 30), dt=0.2)  # 18000 samples
    best = fit_best_model(long, max_nfev=3)
    assert best.dt_ == pytest.approx(0.2 * BEST_PARAMS["sample_time_multiple"])
    assert best.max_lag_ == BEST_PARAMS["n_input_lags"]


# ------------------------------------------------------- block-averaged input history
_BLOCKS = [(3, 4), ((2, 3), (2, 6))]


@pytest.mark.parametrize("blocks", _BLOCKS)
def test_lag_embed_block_means_match_definition(blocks):
    rng = np.random.default_rng(3)
    u, y = rng.normal(size=60), rng.normal(size=60)
    na, nb, nk = 2, 2, 1
    lengths = [4, 4, 4] if blocks == (3, 4) else [3, 3, 6, 6]
    X, target = lag_embed(u, y, n_output_lags=na, n_input_lags=nb, input_delay=nk,
                          input_blocks=blocks)
    m = nb + nk + sum(lengths)
    rows = []
    for t in range(m, 60):
        row = [y[t - 1], y[t - 2], u[t - 1 - nk], u[t - 2 - nk]]
        end = t - nk - nb  # the first block ends at u[end - 1]
        for length in lengths:
            row.append(u[end - length:end].mean())
            end -= length
        rows.append(row)
    np.testing.assert_allclose(X, rows, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(target, y[m:])
    np.testing.assert_allclose(input_features(u, nb, nk, blocks)[m:], X[:, na:],
                               rtol=1e-12, atol=1e-12)


@pytest.fixture(scope="module")
def blocked(record):
    u, y = record
    return NARXModel(hidden_layer_size=3, input_blocks=((2, 3), (2, 5)), random_state=0,
                     max_nfev=10, predict_increment=True).fit(u, y, dt=0.2)


def test_blocked_model_history_length(blocked):
    assert blocked.n_input_history_ == 2 + 16
    assert blocked.max_lag_ == 18
    assert blocked.regressor_.n_features_in_ == 2 + 2 + 4


@pytest.mark.parametrize("N", [7, 30])
def test_blocked_predict_horizon_matches_simulation_and_finite_differences(blocked, record,
                                                                            N):
    # N = 30: the future inputs slide into the block means within the horizon
    u, y = record
    model, k = blocked, 200
    y_past, u_past = y[:k + 1], u[:k]
    u_future = u[k:k + N] + 0.1
    yhat, D = model.predict_horizon(y_past, u_past, u_future)
    u_all = np.concatenate([u_past, u_future, [0.0]])
    m = model.max_lag_
    sim = model.simulate(u_all[k + 1 - m:], y_past[-m:])
    np.testing.assert_allclose(yhat, sim[m:m + N], rtol=1e-12, atol=1e-12)
    eps = 1e-6
    fd = np.empty((N, N))
    for j in range(N):
        up, um = u_future.copy(), u_future.copy()
        up[j] += eps
        um[j] -= eps
        fd[:, j] = (model.predict_horizon(y_past, u_past, up)[0]
                    - model.predict_horizon(y_past, u_past, um)[0]) / (2 * eps)
    np.testing.assert_allclose(D, fd, rtol=1e-6, atol=1e-9)
    assert np.all(D[np.triu_indices(N, k=1)] == 0.0)
    if N == 30:  # an input 5+ samples back enters only through a block mean
        assert np.abs(D[25:, :15]).max() > 0


def test_blocked_k_step_agrees_with_predict_horizon(blocked, record):
    u, y = record
    k = 5
    yk = blocked.predict_k_step(u, y, k)
    for t in (100, 377, 599):
        yh, _ = blocked.predict_horizon(y[:t - k + 1], u[:t - k], u[t - k:t])
        assert yk[t] == pytest.approx(yh[-1], rel=1e-12)


def test_blocked_multistep_sensitivities_match_finite_differences(record):
    u, y = record
    blocks = (2, 4)
    model = NARXModel(hidden_layer_size=3, input_blocks=blocks, random_state=0,
                      max_nfev=5).fit(u, y, dt=1.0)
    net = model._fitted_net()
    U = input_features(u, model.n_input_lags, 0, blocks)
    starts = np.array([20, 333])
    _, S = rollout(net, y, U, starts, 5, model.n_output_lags, sensitivities=True)
    eps = 1e-6
    for j in range(0, net.theta.size, 3):
        tp, tm = net.theta.copy(), net.theta.copy()
        tp[j] += eps
        tm[j] -= eps
        fp, _ = rollout(net.with_theta(tp), y, U, starts, 5, model.n_output_lags)
        fm, _ = rollout(net.with_theta(tm), y, U, starts, 5, model.n_output_lags)
        np.testing.assert_allclose(S[:, :, j], (fp - fm) / (2 * eps), rtol=1e-5, atol=1e-7)


def test_blocked_save_load_round_trip_is_exact(tmp_path, blocked, record):
    u, y = record
    path = tmp_path / "blocked.npz"
    blocked.save(path)
    loaded = NARXModel.load(path)
    assert loaded.input_blocks == ((2, 3), (2, 5))
    assert loaded.n_input_history_ == blocked.n_input_history_
    m = blocked.max_lag_
    np.testing.assert_array_equal(loaded.simulate(u, y[:m]), blocked.simulate(u, y[:m]))
    a = blocked.predict_horizon(y[:40], u[:39], u[39:46])
    b = loaded.predict_horizon(y[:40], u[:39], u[39:46])
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


@pytest.mark.parametrize(("blocks", "match"), [
    ((3,), "`input_blocks` must be None, a pair"),
    ("ab", "`input_blocks` must be None, a pair"),
    ((0, 5), "`n_blocks` must be an integer >= 1"),
    (((2, 3), (1, 0)), "`block_length` must be an integer >= 1"),
])
def test_bad_input_blocks_raise(blocks, match):
    with pytest.raises(ValueError, match=match):
        NARXModel(input_blocks=blocks).fit(_u, _y, dt=1.0)


def test_blocked_predict_horizon_needs_the_long_input_history(blocked, record):
    u, y = record
    with pytest.raises(ValueError, match="n_input_history_ = 18"):
        blocked.predict_horizon(y[:10], u[:9], u[9:16])


def test_control_preset_uses_its_parameters(record):
    from cstrctl.data import IODataset
    from cstrctl.narx import CONTROL_PARAMS, fit_control_model

    u, y = record
    part = IODataset(u=np.tile(u, 4), y=np.tile(y, 4), dt=0.2)  # 2400 samples each
    model = fit_control_model([part, part], max_nfev=3, input_tanks=((50.0, 0.1),),
                              tank_length=200, output_floor=None)
    assert model.dt_ == pytest.approx(0.2)
    assert model.n_input_history_ == 200
    assert model.n_train_samples_ == 4800
    with pytest.raises(ValueError, match=r"no training row: max_lag = 3000 .*longest 2400"):
        fit_control_model([part, part], max_nfev=3)     # the preset's 600-s window
    kept = ("predict_increment", "loss", "hidden_layer_size", "focus_region")
    assert {k: model.get_params()[k] for k in kept} == {k: CONTROL_PARAMS[k] for k in kept}
