"""NARXModel.to_iosystem: the model as a python-control system equals NARXModel.simulate."""

import warnings

import numpy as np
import pytest
from sklearn.exceptions import NotFittedError

from cstrctl.data import IdentificationConfig, IODataset, generate_identification_data
from cstrctl.narx import NARXModel

control = pytest.importorskip("control")

#: Small structures of every family: the paper's, an input delay, input blocks (one group
#: and groups that lengthen), a coarser sample time, the other activation, the increment
#: output and differenced inputs (the network's fixed linear maps), low-pass input filters,
#: tank filters (a nonlinear input memory).
STRUCTURES = {
    "paper": {"n_output_lags": 2, "n_input_lags": 2},
    "delay": {"n_output_lags": 2, "n_input_lags": 3, "input_delay": 2},
    "blocks": {"n_output_lags": 2, "n_input_lags": 2, "input_blocks": (4, 5),
               "predict_increment": True},
    "block-groups": {"n_output_lags": 3, "n_input_lags": 1, "input_delay": 1,
                     "input_blocks": ((2, 3), (2, 7)), "activation": "logistic"},
    "coarse": {"n_output_lags": 1, "n_input_lags": 4, "sample_time_multiple": 5,
               "difference_inputs": True},
    "differences": {"n_output_lags": 2, "n_input_lags": 2, "difference_inputs": True},
    "filters": {"n_output_lags": 1, "n_input_lags": 2, "input_filters": (4.0, 12.0),
                "filter_length": 40, "predict_increment": True},
    "tanks": {"n_output_lags": 1, "n_input_lags": 1, "input_tanks": ((6.0, 1.5), (15.0, 2.0)),
              "tank_length": 40, "predict_increment": True},
}


def _stable_record(seed, n_samples=800):
    """A stable nonlinear system with an input delay and a slow input memory (the kind
    of dynamics each structure models), so free runs of the fitted models stay bounded
    and round-off is not amplified."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1.0, 1.0, n_samples // 8 + 1), 8)[:n_samples]
    y = np.zeros(n_samples)
    for t in range(30, n_samples):
        y[t] = (0.5 * y[t - 1] + 0.2 * y[t - 2] + 0.4 * np.tanh(2.0 * u[t - 2])
                + 0.3 * u[t - 30:t - 10].mean() + 0.1 * y[t - 1] * u[t - 1])
    return IODataset(u=u, y=y, dt=0.5)


@pytest.fixture(scope="module")
def records():
    out = {seed: _stable_record(seed) for seed in (0, 3)}
    out["cstr"] = generate_identification_data(IdentificationConfig(n_samples=800, seed=0))
    return out


def _fit(params, data, seed):
    model = NARXModel(**params, hidden_layer_size=4, init_max_iter=100, max_nfev=40,
                      random_state=seed)
    with warnings.catch_warnings():  # short fits on purpose
        warnings.simplefilter("ignore")
        return model.fit(data)


def _record(model, data):
    from cstrctl.data import decimate_io

    return decimate_io(data.u, data.y, model.sample_time_multiple)


def _response(model, u, y, name=None):
    m = model.max_lag_
    sys = model.to_iosystem(name=name)
    t = model.dt_ * np.arange(u.size - m)
    return sys, control.input_output_response(sys, t, u[m:],
                                              model.iosystem_state(y[:m], u[:m]))


@pytest.mark.parametrize("seed", [0, 3])
@pytest.mark.parametrize("structure", STRUCTURES)
def test_input_output_response_is_simulate(records, structure, seed):
    data = records[seed]
    model = _fit(STRUCTURES[structure], data, seed)
    u, y = _record(model, data)
    sys, resp = _response(model, u, y, name=f"narx-{structure}")
    m = model.max_lag_
    expected = model.simulate(u, y[:m])[m:]
    assert sys.dt == model.dt_ and sys.name == f"narx-{structure}"
    assert (sys.ninputs, sys.noutputs) == (1, 1)
    assert sys.nstates == model.n_output_lags + model.n_input_history_
    assert np.max(np.abs(resp.outputs - expected)) <= 1e-12
    assert np.ptp(expected) > 0.1  # a response worth comparing, not a constant


@pytest.mark.parametrize("structure", ["paper", "blocks"])
def test_input_output_response_is_simulate_on_the_cstr(records, structure):
    """On the plant's record: the one-step map is the model's to the last bits, and the
    free run follows simulate's to 1e-12 relative (a matrix-vector product may be summed
    in another order than simulate's matrix product; the paper's structure free-runs
    into a limit cycle, which carries such a difference along)."""
    model = _fit(STRUCTURES[structure], records["cstr"], 0)
    u, y = _record(model, records["cstr"])
    m = model.max_lag_
    sys, resp = _response(model, u, y)
    np.testing.assert_allclose(resp.outputs, model.simulate(u, y[:m])[m:], rtol=1e-12,
                               atol=0)
    one_step = model.predict_one_step(u, y)
    for k in (m, m + 1, m + 50, y.size - 1):
        x = model.iosystem_state(y[:k], u[:k])
        assert sys.output(0.0, x, [0.0])[0] == pytest.approx(one_step[k], rel=1e-14)


@pytest.mark.parametrize("structure", ["paper", "blocks"])
def test_state_is_the_lag_window(records, structure):
    model = _fit(STRUCTURES[structure], records[0], 0)
    u, y = _record(model, records[0])
    m = model.max_lag_
    sys = model.to_iosystem()
    states = control.input_output_response(
        sys, model.dt_ * np.arange(u.size - m), u[m:], model.iosystem_state(y[:m], u[:m]),
        return_states=True).states
    yhat = model.simulate(u, y[:m])
    na, H = model.n_output_lags, model.n_input_history_
    for j in (0, 1, 17, u.size - m - 1):
        k = m + j  # the state at time k: the outputs and inputs before k
        assert np.allclose(states[:na, j], yhat[k - na:k][::-1], rtol=0, atol=1e-12)
        assert np.array_equal(states[na:, j], u[k - H:k][::-1])
    assert sys.state_labels[:na + 1] == [f"y_lag{i}" for i in range(1, na + 1)] + ["u_lag1"]
    assert sys.state_labels[-1] == f"u_lag{H}"
    assert sys.input_labels == ["u"] and sys.output_labels == ["yhat"]


@pytest.mark.parametrize(("structure", "gain"), [("paper", 0.2), ("delay", 0.5),
                                                  ("blocks", 0.3)])
def test_interconnect_closes_a_loop(records, structure, gain):
    """A proportional loop around the model built with control.interconnect equals the
    same loop stepped by hand with the model's one-step prediction."""
    model = _fit(STRUCTURES[structure], records[0], 0)
    u0, y0 = _record(model, records[0])
    m = model.max_lag_
    plant = model.to_iosystem(name="narx")
    k_p = control.nlsys(None, lambda t, x, u, params: np.array([1.0 + gain * (u[0] - u[1])]),
                        inputs=["r", "y"], outputs=["u"], dt=model.dt_, name="p")
    loop = control.interconnect([plant, k_p], connections=[["narx.u", "p.u"],
                                                           ["p.y", "narx.yhat"]],
                                inplist=["p.r"], outlist=["narx.yhat", "p.u"],
                                dt=model.dt_)
    n = 60
    r = np.full(n, y0[m:].mean())
    resp = control.input_output_response(loop, model.dt_ * np.arange(n), r,
                                         model.iosystem_state(y0[:m], u0[:m]))
    y_hist, u_hist = list(y0[:m]), list(u0[:m])
    yhat = model.simulate(u0[:m + 1], y0[:m])[m]  # yhat(k0) from the initial window
    for k in range(n):
        u = 1.0 + gain * (r[k] - yhat)
        assert resp.outputs[1, k] == pytest.approx(u, abs=1e-10)
        assert resp.outputs[0, k] == pytest.approx(yhat, abs=1e-10)
        y_hist.append(yhat)
        u_hist.append(u)
        yhat = model.simulate(np.append(u_hist[-m:], 0.0), y_hist[-m:])[m]


def test_unfitted_model_and_short_history_are_errors(records):
    with pytest.raises(NotFittedError):
        NARXModel().to_iosystem()
    with pytest.raises(NotFittedError):
        NARXModel().iosystem_state([1.0, 2.0], [1.0, 2.0])
    model = _fit(STRUCTURES["blocks"], records[0], 0)
    H = model.n_input_history_
    with pytest.raises(ValueError, match=r"`y_past` must hold at least n_output_lags = 2 "
                                         r"outputs; got 1"):
        model.iosystem_state([1.0], np.ones(H))
    with pytest.raises(ValueError, match=rf"`u_past` must hold at least n_input_history_ = "
                                         rf"{H} inputs; got {H - 1}"):
        model.iosystem_state([1.0, 2.0], np.ones(H - 1))
    with pytest.raises(ValueError, match=r"`u_past` must be finite"):
        model.iosystem_state([1.0, 2.0], np.full(H, np.nan))
