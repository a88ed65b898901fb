"""NARXModel(focus_region=..., focus_weight=...): the one-step LM weighted to a region.

Against truth: the weighted least-squares problem the LM solves equals an explicit
weighted one (same residual vector as repeating rows), a weight of 1 is the unweighted
fit exactly, the rows inside the region get the weight (computed from the row's newest
input and output), weighting a region lowers the fit's error there, the parameters
survive the model file, and bad values raise naming the parameter.
"""

import numpy as np
import pytest

from cstrctl.data import IODataset
from cstrctl.narx import FOCUS_PARAMS, NARXModel, NARXRegressor, lag_embed

# the small fits stop at their evaluation budget on purpose
pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")


def _record(seed, n_samples=1200):
    """A stable system that is fast for u < 0 and slow for u > 0 (two regimes)."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1.0, 1.0, n_samples // 12 + 1), 12)[:n_samples]
    y = np.zeros(n_samples)
    for t in range(1, n_samples):
        a = 0.5 if u[t - 1] < 0 else 0.97
        y[t] = a * y[t - 1] + (1 - a) * np.tanh(2.0 * u[t - 1]) + 0.05 * u[t - 1] ** 2
    return IODataset(u=u, y=y, dt=1.0)


COMMON = {"n_output_lags": 1, "n_input_lags": 2, "hidden_layer_size": 3,
          "predict_increment": True, "max_nfev": 30, "solver": "normal",
          "random_state": 0}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_weight_one_is_the_unweighted_fit(seed):
    data = _record(seed)
    plain = NARXModel(**COMMON).fit(data)
    ones = NARXModel(**COMMON, focus_region=(0.0, -10.0), focus_weight=1.0).fit(data)
    np.testing.assert_array_equal(plain.regressor_._theta(), ones.regressor_._theta())


@pytest.mark.parametrize(("seed", "region", "nk"), [(0, (0.0, 0.0), 0), (1, (0.3, -0.2), 0),
                                                    (2, (-0.5, 0.1), 2)])
def test_rows_inside_the_region_get_the_weight(seed, region, nk):
    data = _record(seed, 300)
    model = NARXModel(**{**COMMON, "input_delay": nk}, focus_region=region,
                      focus_weight=7.0)
    u, y = np.ravel(data.u), np.ravel(data.y)
    X, _ = lag_embed(u, y, n_output_lags=1, n_input_lags=2, input_delay=nk)
    rows_t = np.arange(model.n_initial_samples, y.size)
    w = model._row_weights(u, y, rows_t)
    # the regressor row predicting y(t): column 0 is y(t-1), column 1 is u(t-1-nk)
    inside = (X[:, 1] >= region[0]) & (X[:, 0] >= region[1])
    np.testing.assert_array_equal(w, np.where(inside, 7.0, 1.0))
    assert 0 < inside.sum() < inside.size


@pytest.mark.parametrize("seed", [0, 1])
def test_weighted_lm_equals_repeated_rows(seed):
    """Integer weights w_i in the LM are the residuals of rows repeated w_i times (the
    normal equations are the same), so both fits reach the same weights."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (200, 2))
    y = np.tanh(X[:, 0] - X[:, 1]) + 0.1 * X[:, 0] ** 2
    w = rng.integers(1, 4, y.size).astype(float)
    params = {"hidden_layer_size": 2, "max_nfev": 15, "solver": "normal", "alpha": 0.0,
              "scale": False, "random_state": 0}
    weighted = NARXRegressor(**params)._fit(X, y, w)
    reg = NARXRegressor(**params)
    # the same start: the MLP initialisation on the unrepeated rows
    start = NARXRegressor(**{**params, "max_nfev": 0}).fit(X, y)
    from cstrctl.narx import _net
    from cstrctl.narx._lm import levenberg_marquardt
    rep = np.repeat(np.arange(y.size), w.astype(int))
    Xr, yr = X[rep], y[rep]
    scale = np.sqrt(w.mean())  # the weights are normalised to mean 1

    def residuals(th):
        return (_net.forward_scaled(th, Xr, 2, "tanh")[0] - yr) / scale

    def jacobian(th):
        return _net.jacobian_scaled(th, Xr, 2, "tanh") / scale

    result = levenberg_marquardt(residuals, jacobian, start._theta(),
                                 n_data_residuals=yr.size, max_nfev=15, tol=1e-8,
                                 solver="normal")
    reg._set_weights(result.x, 2)
    np.testing.assert_allclose(weighted._theta(), reg._theta(), rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_focus_lowers_the_error_inside_the_region(seed):
    data, test = _record(seed), _record(seed + 10)
    plain = NARXModel(**COMMON).fit(data)
    focus = NARXModel(**COMMON, focus_region=(0.0, -10.0), focus_weight=100.0).fit(data)
    u, y = np.ravel(test.u), np.ravel(test.y)
    m = plain.max_lag_
    inside = u[m - 1:-1] >= 0.0

    def err(model):
        e = model.predict_one_step(u, y)[m:] - y[m:]
        return np.sqrt(np.mean(e[inside] ** 2))

    assert err(focus) < err(plain)


def test_focus_survives_the_model_file(tmp_path):
    model = NARXModel(**COMMON, focus_region=(0.1, 0.2), focus_weight=5.0).fit(_record(0))
    path = tmp_path / "m.npz"
    model.save(path)
    back = NARXModel.load(path)
    assert tuple(back.focus_region) == (0.1, 0.2) and back.focus_weight == 5.0
    u, y = np.ravel(_record(1).u), np.ravel(_record(1).y)
    m = model.max_lag_
    np.testing.assert_array_equal(back.simulate(u, y[:m]), model.simulate(u, y[:m]))


@pytest.mark.parametrize(("params", "match"), [
    ({"focus_region": (0.0,)}, "`focus_region` must be None or a pair"),
    ({"focus_region": "ab"}, "`focus_region` must be None or a pair"),
    ({"focus_region": (0.0, np.nan)}, "`focus_region` must be None or a pair"),
    ({"focus_region": (True, 0.0)}, "`focus_region` must be None or a pair"),
    ({"focus_region": 3.0}, "`focus_region` must be None or a pair"),
    ({"focus_weight": 0.0}, "`focus_weight` must be a finite number > 0"),
    ({"focus_weight": -1.0}, "`focus_weight` must be a finite number > 0"),
    ({"focus_weight": np.inf}, "`focus_weight` must be a finite number > 0"),
    ({"focus_weight": "2"}, "`focus_weight` must be a finite number > 0"),
    ({"focus_region": (0.0, 0.0), "loss": "k_step"}, "weighs the one-step LM fit only"),
    ({"focus_region": (0.0, 0.0), "early_stopping": True, "validation_metric": "free_run"},
     "weighs the one-step LM fit only"),
])
def test_bad_focus_parameters_raise(params, match):
    with pytest.raises(ValueError, match=match):
        NARXModel(**{**COMMON, **params}).fit(_record(0, 300))


def test_focus_preset_is_a_valid_one_step_recipe():
    model = NARXModel(**FOCUS_PARAMS)
    model._check_params()
    assert model.n_initial_samples == FOCUS_PARAMS["filter_length"]
    assert model.n_network_inputs == 1 + 2 + len(FOCUS_PARAMS["input_filters"])

