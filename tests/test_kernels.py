"""The fast prediction and optimisation paths against truth (docs/design.md section 4).

- ``NARXModel.prepare_horizon(...).predict`` (the past inputs' part computed once per
  step) against the one-call algorithm it replaced (:func:`_reference_predict_horizon`,
  every raw input lag gathered per plan) and finite differences, for the paper's
  structure, block-averaged input memory (the control model's kind), input delays and
  both activations; numba's kernel and the numpy path alike.
- Each compiled kernel against its interpreted source or its numpy twin: the box QP
  (and a brute-force minimiser), the NNMPC's compiled Gauss-Newton solve against the
  Python optimiser (plans, iterations, status) and closed loops with either path, the
  RK4 of the ideal NMPC and of the peak guard's parallel plant (against the RK4 on the
  plant's numpy right-hand side).
"""

from __future__ import annotations

import importlib.util
import os
import pathlib
import subprocess
import sys
import warnings

import numpy as np
import pytest

from cstrctl import CSTR, CSTRParams
from cstrctl._compiled import ENV_VAR, compiled
from cstrctl._constants import BIAS_CORRECTIONS
from cstrctl.controllers import NNMPC, NNMPCConfig, _qp, _rk4
from cstrctl.controllers import nnmpc as nnmpc_module
from cstrctl.data import IdentificationConfig, generate_identification_data
from cstrctl.narx import NARXModel, _horizon, _kernel
from cstrctl.narx._embedding import block_matrix
from cstrctl.simulation import run_closed_loop, scenario

pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")

ROOT = pathlib.Path(__file__).resolve().parents[1]
HAS_NUMBA = _kernel.horizon_kernel() is not None
needs_numba = pytest.mark.skipif(not HAS_NUMBA, reason="numba (the 'fast' extra) not "
                                                       "installed")


def _reference_predict_horizon(model, y_past, u_past, u_future):
    """The one-call algorithm before prepare_horizon: all raw input lags of every row
    gathered and multiplied per plan, the Jacobian by the forward recursion."""
    net = model._fitted_net()
    na, nk = model.n_output_lags, model.input_delay
    A, a, v, c, lin = net.unscaled_weights()
    T = block_matrix(model.n_input_lags, model._blocks())
    nb = T.shape[0]
    Ay, Au, ly, lu = A[:na], T @ A[na:], lin[:na], T @ lin[na:]
    p = nb + nk
    N = u_future.size
    uall = np.concatenate([u_past[-p:], u_future])
    idx = (p - nk) + np.arange(N)[:, None] - np.arange(nb)
    Ui = uall[idx]
    Zu, Cu = Ui @ Au + a, Ui @ lu + c
    logistic = net.activation == "logistic"
    ybuf = np.empty(na + N)
    ybuf[:na] = y_past[-na:]
    H = np.empty((N, a.size))
    for i in range(N):
        ylags = ybuf[i:na + i][::-1]
        z = ylags @ Ay + Zu[i]
        H[i] = 0.5 * (1.0 + np.tanh(0.5 * z)) if logistic else np.tanh(z)
        ybuf[na + i] = Cu[i] + ylags @ ly + H[i] @ v
    Vd = (H * (1.0 - H) if logistic else 1.0 - H * H) * v
    Gy, Gu = Vd @ Ay.T + ly, Vd @ Au.T + lu
    D = np.zeros((na + N, N))
    for i in range(N):
        D[na + i] = Gy[i] @ D[i:na + i][::-1]
        for lag in range(nb):
            j = idx[i, lag] - p
            if j >= 0:
                D[na + i, j] += Gu[i, lag]
    return ybuf[na:], D[na:]


def _steps(n, seed, hold=8):
    rng = np.random.default_rng(seed)
    return np.repeat(rng.uniform(-1.5, 1.5, n // hold + 1), hold)[:n]


@pytest.fixture(scope="module")
def record():
    u = _steps(600, 0)
    y = np.zeros(u.size)
    for t in range(2, u.size - 1):
        y[t + 1] = 0.6 * y[t] + 0.2 * y[t - 1] + 0.5 * np.tanh(u[t] - 0.3 * y[t]) \
            + 0.1 * u[t - 1]
    return u, y


STRUCTURES = {
    "paper": {},
    "paper-seed1": {"random_state": 1},
    "control-blocks": {"input_blocks": (4, 5), "predict_increment": True},
    "block-groups": {"input_blocks": ((2, 3), (2, 5)), "difference_inputs": True},
    "delayed": {"input_delay": 2, "n_input_lags": 3},
    "delayed-blocks-logistic": {"input_delay": 1, "input_blocks": (3, 4),
                                "activation": "logistic"},
}


@pytest.fixture(scope="module", params=list(STRUCTURES), ids=list(STRUCTURES))
def model(request, record):
    u, y = record
    kw = {"hidden_layer_size": 4, "random_state": 0, "max_nfev": 10,
          **STRUCTURES[request.param]}
    return NARXModel(**kw).fit(u, y, dt=1.0)


@pytest.fixture(params=["kernel", "numpy"])
def path(request, monkeypatch):
    """Run the numba kernels or the numpy paths (the latter also where numba is there)."""
    if request.param == "kernel" and not HAS_NUMBA:
        pytest.skip("numba (the 'fast' extra) not installed")
    if request.param == "numpy":
        monkeypatch.setattr(_horizon, "horizon_kernel", lambda: None)
        monkeypatch.setattr(_qp, "compiled", lambda func: None)
        monkeypatch.setattr(nnmpc_module, "gauss_newton_kernel", lambda: None)
    return request.param


# ------------------------------------------------------------ the per-step prediction
@pytest.mark.parametrize("N", [1, 7, 30])
def test_prepared_prediction_equals_the_one_call_algorithm(model, path, record, N):
    u, y = record
    rng = np.random.default_rng(N)
    for k in (60, 211, 480):
        y_past, u_past = y[:k + 1], u[:k]
        context = model.prepare_horizon(y_past, u_past, N)
        for _ in range(3):  # several plans from one past
            u_future = rng.uniform(-1.5, 1.5, N)
            yhat, D = context.predict(u_future)
            y_ref, D_ref = _reference_predict_horizon(model, y_past, u_past, u_future)
            np.testing.assert_allclose(yhat, y_ref, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(D, D_ref, rtol=1e-10, atol=1e-12)
            # predict_horizon is the two steps in one call
            y_one, D_one = model.predict_horizon(y_past, u_past, u_future)
            np.testing.assert_array_equal(y_one, yhat)
            np.testing.assert_array_equal(D_one, D)


def test_prepared_jacobian_matches_finite_differences(model, path, record):
    u, y = record
    N, k, eps = 12, 300, 1e-6
    context = model.prepare_horizon(y[:k + 1], u[:k], N)
    u_future = u[k:k + N] + 0.1
    _, D = context.predict(u_future)
    fd = np.empty((N, N))
    for j in range(N):
        up, um = u_future.copy(), u_future.copy()
        up[j] += eps
        um[j] -= eps
        fd[:, j] = (context.predict(up)[0] - context.predict(um)[0]) / (2 * eps)
    np.testing.assert_allclose(D, fd, rtol=1e-6, atol=1e-9)
    # causality: y(k+1+i) depends on u(k+j) only for j <= i - nk
    assert np.all(D[np.triu_indices(N, k=1 - model.input_delay)] == 0.0)


def test_context_keeps_its_own_copy_of_the_past(model, record):
    u, y = record
    y_past, u_past = y[:201].copy(), u[:200].copy()
    context = model.prepare_horizon(y_past, u_past, 7)
    plan = np.linspace(-1.0, 1.0, 7)
    before = context.predict(plan)
    y_past[:] = 0.0  # the controller updates its histories in place
    u_past[:] = 5.0
    after = context.predict(plan)
    np.testing.assert_array_equal(before[0], after[0])
    np.testing.assert_array_equal(before[1], after[1])


@pytest.mark.parametrize(("call", "match"), [
    (lambda m, y, u: m.prepare_horizon(y[:1], u[:100], 7), "`y_past` must have at least"),
    (lambda m, y, u: m.prepare_horizon(y[:101], u[:1], 7), "`u_past` must have at least"),
    (lambda m, y, u: m.prepare_horizon(y[:101], u[:100], 0), "at least one entry"),
    (lambda m, y, u: m.prepare_horizon(y[:101], u[:100], 7).predict(np.ones(6)),
     r"`u_future` must have N = 7 entries \(the prepared horizon\); got 6"),
])
def test_prepare_horizon_rejects_bad_arguments(record, call, match):
    u, y = record
    m = NARXModel(hidden_layer_size=2, input_blocks=(2, 4), random_state=0,
                  max_nfev=2).fit(u, y, dt=1.0)
    with pytest.raises(ValueError, match=match):
        call(m, y, u)


@needs_numba
def test_compiled_recursion_is_its_interpreted_source(model, record):
    u, y = record
    rng = np.random.default_rng(3)
    kernel = _kernel.horizon_kernel()
    for k in (50, 400):
        y_start, Z, C, *weights = model.prepare_horizon(y[:k + 1], u[:k], 9) \
            .kernel_arguments()
        u_future = rng.uniform(-1.5, 1.5, 9)
        compiled = kernel(y_start, Z, C, u_future, *weights)
        interpreted = _kernel._recursion(y_start, Z, C, u_future, *weights)
        np.testing.assert_array_equal(compiled[0], interpreted[0])
        np.testing.assert_array_equal(compiled[1], interpreted[1])


# -------------------------------------------------------------------------- box QP
def _qp_problems(n, count, seed):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        L = rng.normal(size=(n, n))
        H = L @ L.T + 0.1 * np.eye(n)
        g = rng.normal(size=n) * 3
        lb, ub = -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        yield H, g, lb, ub, np.clip(rng.normal(size=n), lb, ub)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_box_qp_paths_agree_and_satisfy_kkt(n):
    for H, g, lb, ub, x0 in _qp_problems(n, 40, n):
        x_np = _qp._box_qp_numpy(H, g, lb, ub, x0, 50)
        x_loops = _qp._box_qp_loops(H, g, lb, ub, x0, 50)
        np.testing.assert_allclose(x_loops, x_np, rtol=0, atol=1e-12)
        # KKT of the box: the gradient vanishes on the free variables and points
        # outwards at the active bounds
        grad = H @ x_loops + g
        free = (x_loops > lb) & (x_loops < ub)
        assert np.all(np.abs(grad[free]) <= 1e-9)
        assert np.all(grad[x_loops <= lb] >= -1e-9)
        assert np.all(grad[x_loops >= ub] <= 1e-9)


@needs_numba
def test_compiled_box_qp_is_its_interpreted_source():
    kernel = _qp.compiled(_qp._box_qp_loops)
    for n in (1, 2, 4, 7):
        for H, g, lb, ub, x0 in _qp_problems(n, 30, 10 + n):
            np.testing.assert_array_equal(kernel(H, g, lb, ub, x0, 50),
                                          _qp._box_qp_loops(H, g, lb, ub, x0, 50))


# ------------------------------------------- the NNMPC's compiled solve and closed loop
@pytest.fixture(scope="module")
def cstr_model():
    """A small blocked-memory model of the CSTR at the controller's 0.2 s."""
    data = generate_identification_data(IdentificationConfig(n_samples=3000, seed=0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return NARXModel(hidden_layer_size=5, input_blocks=(4, 25), predict_increment=True,
                         random_state=0, max_nfev=30).fit(data)


CONFIGS = [
    {},
    {"Nu": 1},
    {"Nu": 3, "rho": 0.5},
    {"N1": 2, "N2": 9, "u_max": 2.5},
    {"du_max": 0.3, "rho": 0.01},
]


@needs_numba
@pytest.mark.parametrize("kw", CONFIGS, ids=lambda kw: ",".join(kw) or "default")
def test_compiled_solve_gives_the_python_optimisers_plans(cstr_model, monkeypatch, kw):
    fast = NNMPC(cstr_model, NNMPCConfig(**kw))
    rng = np.random.default_rng(len(kw))
    cases = []
    for _ in range(25):
        y_past = 19.0 + 3.0 * rng.uniform(size=2)
        u_past = np.repeat(rng.uniform(0.2, 3.8, 8), 13)[:cstr_model.n_input_history_]
        cases.append((y_past, u_past, 18.0 + 4.0 * rng.uniform()))
    plans = [fast.plan(*case) for case in cases]
    # every call has the warm-up's argument types: no second compilation in a step
    assert len(nnmpc_module.gauss_newton_kernel().signatures) == 1
    monkeypatch.setattr(nnmpc_module, "gauss_newton_kernel", lambda: None)
    slow = NNMPC(cstr_model, NNMPCConfig(**kw))
    for case, plan in zip(cases, plans, strict=True):
        ref = slow.plan(*case)
        np.testing.assert_allclose(plan.u, ref.u, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(plan.y, ref.y, rtol=1e-12)
        assert (plan.iterations, plan.status, plan.success, plan.message) == (
            ref.iterations, ref.status, ref.success, ref.message)
        assert plan.cost == pytest.approx(ref.cost, rel=1e-10, abs=1e-14)


@needs_numba
@pytest.mark.parametrize("bias", BIAS_CORRECTIONS)  # every estimate, including new ones
def test_closed_loop_is_the_same_with_either_path(cstr_model, monkeypatch, bias):
    plant, sc = CSTR(), scenario("steps", n_samples=160)
    config = NNMPCConfig(bias_correction=bias)
    fast = run_closed_loop(plant, NNMPC(cstr_model, config), sc)
    for target, name in ((_horizon, "horizon_kernel"), (nnmpc_module, "gauss_newton_kernel")):
        monkeypatch.setattr(target, name, lambda: None)
    monkeypatch.setattr(_qp, "compiled", lambda func: None)
    slow = run_closed_loop(plant, NNMPC(cstr_model, config), sc)
    assert fast.metrics().iae == pytest.approx(slow.metrics().iae, rel=1e-9)
    np.testing.assert_allclose(fast.u, slow.u, rtol=1e-8, atol=1e-10)
    np.testing.assert_array_equal(fast.iterations, slow.iterations)
    assert fast.n_failed == slow.n_failed == 0


# ------------------------------------------- the RK4 of the ideal NMPC and the peak guard
#: Plants whose equations the RK4 integrates: nominal and two mismatches.
RK4_PLANTS = [CSTR(), CSTR(CSTRParams().replace(k1=1.1, Cb1=22.0)),
              CSTR(CSTRParams().replace(k2=0.8, w2=0.12))]

#: States ``[h, Cb]``: on the upper branch, low, and below ``h_min`` (the clamped level).
RK4_STATES = [(25.0, 21.0), (100.0, 22.5), (2.0, 5.0), (1e-5, 20.0)]


def _rk4_cases(seed):
    rng = np.random.default_rng(seed)
    for plant in RK4_PLANTS:
        for x in RK4_STATES:
            for substeps in (1, 4):
                yield plant, np.array(x), rng.uniform(0.0, 4.0, 7), substeps


@needs_numba
def test_compiled_rk4_is_its_interpreted_source():
    horizon, sample = _rk4._horizon_kernel(), _rk4._sample_kernel()
    assert horizon is not _rk4._rk4_horizon_loops and sample is not _rk4._rk4_sample_loops
    for plant, x, u, substeps in _rk4_cases(0):
        args = (x[0], x[1], u, 0.2, substeps, *_rk4._constants(plant))
        y, dy = np.empty(7), np.zeros((7, 7))
        y_ref, dy_ref = np.empty(7), np.zeros((7, 7))
        horizon(*args, y, dy)
        _rk4._rk4_horizon_loops(*args, y_ref, dy_ref)
        np.testing.assert_allclose(y, y_ref, rtol=1e-13)
        np.testing.assert_allclose(dy, dy_ref, rtol=1e-12, atol=1e-14)
        args = (x[0], x[1], u[0], 0.2, substeps, *_rk4._constants(plant))
        np.testing.assert_allclose(sample(*args), _rk4._rk4_sample_loops(*args), rtol=1e-13)


def _numpy_rk4(plant, x, w, dt, substeps):
    """RK4 on the plant's numpy ``rhs`` (the guard's parallel plant before the kernel)."""
    f, h = plant.rhs, dt / substeps
    for _ in range(substeps):
        k1 = f(0.0, x, w)
        k2 = f(0.0, x + 0.5 * h * k1, w)
        k3 = f(0.0, x + 0.5 * h * k2, w)
        k4 = f(0.0, x + h * k3, w)
        x = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return x


@pytest.mark.parametrize("compiled_path", [False, True])
def test_rk4_sample_is_the_numpy_rk4_and_the_horizon_its_last_state(compiled_path,
                                                                    monkeypatch):
    if compiled_path and not HAS_NUMBA:
        pytest.skip("numba (the 'fast' extra) not installed")
    if not compiled_path:
        monkeypatch.setattr(_rk4, "_horizon_kernel", lambda: _rk4._rk4_horizon_loops)
        monkeypatch.setattr(_rk4, "_sample_kernel", lambda: _rk4._rk4_sample_loops)
    for plant, x, u, substeps in _rk4_cases(1):
        state = reference = x
        for w in u:
            state = _rk4.rk4_sample(plant, state, w, 0.2, substeps)
            reference = _numpy_rk4(plant, reference, w, 0.2, substeps)
            np.testing.assert_allclose(state, reference, rtol=1e-13)
        # the horizon's last concentration is the state the samples reached
        y, _ = _rk4.rk4_horizon(plant, x, u, 0.2, substeps)
        assert y[-1] == pytest.approx(state[1], rel=1e-13)


# ------------------------------------------------------------------ the compiler helper
def _load(path, source):
    path.write_text(source)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@needs_numba
def test_a_changed_callee_gets_a_new_compiled_name(tmp_path):
    # numba's disk cache checks only the caller's file: the callees' sources must enter
    # the cached name, or an edited callee would load stale machine code
    caller = "def outer(x):\n    return inner(x) + 1.0\n"
    first = _load(tmp_path / "kernels_a.py", caller + "def inner(x):\n    return 2.0 * x\n")
    second = _load(tmp_path / "kernels_b.py", caller + "def inner(x):\n    return 3.0 * x\n")
    k1 = compiled(first.outer, inner=first.inner)
    k2 = compiled(second.outer, inner=second.inner)
    assert (k1(1.0), k2(1.0)) == (3.0, 4.0)
    name1, name2 = k1.py_func.__qualname__, k2.py_func.__qualname__
    assert name1.startswith("outer_") and name2.startswith("outer_") and name1 != name2
    assert first.outer.__qualname__ == "outer"  # the plain source is left as it was


def test_the_environment_variable_turns_the_kernels_off():
    code = ("from cstrctl.controllers._gn_kernel import gauss_newton_kernel\n"
            "from cstrctl.narx._kernel import horizon_kernel\n"
            "print(horizon_kernel() is None, gauss_newton_kernel() is None)")
    env = {**os.environ, ENV_VAR: "0",
           "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, check=True).stdout
    assert out.split() == ["True", "True"]
