"""Tests of the model-predictive controllers: NNMPC, linear MPC, ideal NMPC."""

import control
import numpy as np
import pytest

from cstrctl import CSTR
from cstrctl._constants import METHODS
from cstrctl.controllers import (
    NNMPC,
    ControllerError,
    IdealNMPC,
    LinearMPC,
    LinearMPCConfig,
    MPCConfig,
    NMPCConfig,
    NNMPCConfig,
    _rk4,
)
from cstrctl.controllers._cost import HorizonCost
from cstrctl.controllers._lmpc_qp import QPResult
from cstrctl.controllers._qp import box_qp
from cstrctl.controllers.nmpc import rk4_horizon

PLANT = CSTR()
SS = PLANT.steady_states(1.0)[0]
SCIPY_METHODS = ("L-BFGS-B", "SLSQP", "trf", "gauss-newton")


# ------------------------------------------------------------------ test models
class LinearARX:
    """The plant linearised at ``w1 = u_op`` as an ARX model following the NARX contract:
    ``dy(k+1) = -a1 dy(k) - a2 dy(k-1) + b1 du(k) + b2 du(k-1)`` in deviations."""

    n_output_lags = 2
    n_input_lags = 2
    input_delay = 0
    max_lag_ = 2

    def __init__(self, plant=PLANT, u_op=1.0, dt=0.2, gain=1.0):
        op = plant.steady_states(u_op)[0]
        tf = control.ss2tf(plant.linearize_discrete(op.x, u_op, dt))
        num, den = np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])
        self.a = den[1:] / den[0]
        self.b = gain * num[-2:] / den[0]
        self.y_op, self.u_op, self.dt_ = op.Cb, u_op, dt

    def predict_horizon(self, y_past, u_past, u_future):
        n = len(u_future)
        (a1, a2), (b1, b2) = self.a, self.b
        y0, y1 = y_past[-1] - self.y_op, y_past[-2] - self.y_op
        u1 = u_past[-1] - self.u_op
        s0, s1, su1 = np.zeros(n), np.zeros(n), np.zeros(n)   # d/du of y(k+i), y(k+i-1), u
        yhat, dy = np.empty(n), np.empty((n, n))
        for i in range(n):
            e = np.zeros(n)
            e[i] = 1.0
            ui = u_future[i] - self.u_op
            y_new = -a1 * y0 - a2 * y1 + b1 * ui + b2 * u1
            s_new = -a1 * s0 - a2 * s1 + b1 * e + b2 * su1
            yhat[i], dy[i] = y_new, s_new
            y0, y1, u1 = y_new, y0, ui
            s0, s1, su1 = s_new, s0, e
        return yhat + self.y_op, dy


class TanhNARX:
    """A small random tanh network ``y+ = y + c + v . tanh(W [y - 21, y- - 21, u, u-])``
    with its forward-sensitivity Jacobian (a nonlinear model for gradient checks)."""

    n_output_lags = 2
    n_input_lags = 2
    input_delay = 0
    dt_ = 0.2

    def __init__(self, seed=0):
        rng = np.random.default_rng(seed)
        self.W = rng.normal(scale=0.5, size=(5, 4))
        self.v = rng.normal(scale=0.05, size=5)

    def predict_horizon(self, y_past, u_past, u_future):
        n = len(u_future)
        ys = list(y_past[-2:])
        us = [u_past[-1]]
        sy = [np.zeros(n), np.zeros(n)]
        su = [np.zeros(n)]
        yhat, dy = np.empty(n), np.empty((n, n))
        for i in range(n):
            e = np.zeros(n)
            e[i] = 1.0
            x = np.array([ys[-1] - 21.0, ys[-2] - 21.0, u_future[i], us[-1]])
            hid = np.tanh(self.W @ x)
            g = self.W.T @ (self.v * (1 - hid**2))
            y_new = ys[-1] + hid @ self.v
            s_new = sy[-1] + g[0] * sy[-1] + g[1] * sy[-2] + g[2] * e + g[3] * su[-1]
            yhat[i], dy[i] = y_new, s_new
            ys.append(y_new)
            us.append(u_future[i])
            sy.append(s_new)
            su.append(e)
        return yhat, dy


def fd_jacobian(fun, x, eps=1e-6):
    x = np.asarray(x, dtype=float)
    f0 = np.atleast_1d(fun(x))
    J = np.empty((f0.size, x.size))
    for j in range(x.size):
        dx = np.zeros_like(x)
        dx[j] = eps
        J[:, j] = (np.atleast_1d(fun(x + dx)) - np.atleast_1d(fun(x - dx))) / (2 * eps)
    return J


def steps_loop(ctrl, setpoints=(21.4764, 19.5, 21.0, 18.5, 21.5, 20.0), hold=100):
    """Scenario `steps` with the exact plant: IAE, TV(u), outputs, inputs."""
    r = np.repeat(setpoints, hold)
    x = SS.x.copy()
    ctrl.reset(y0=x[1], u0=1.0, x0=x)
    y, u = np.empty(r.size), np.empty(r.size)
    for k in range(r.size):
        y[k] = x[1]
        u[k] = ctrl.step(y[k], r[k], x=x if ctrl.uses_state else None)
        x = PLANT.step(x, u[k], 0.2)
    iae = 0.2 * np.abs(r - y).sum()
    tv = np.abs(np.diff(np.concatenate([[1.0], u]))).sum()
    return iae, tv, y, u


# ------------------------------------------------------------------- factories
def make_nnmpc(**kw):
    return NNMPC(LinearARX(), NNMPCConfig(**kw))


def make_lmpc(**kw):
    return LinearMPC(PLANT, LinearMPCConfig(**kw))


def make_nmpc(**kw):
    return IdealNMPC(PLANT, NMPCConfig(**kw))


FACTORIES = {"nnmpc": make_nnmpc, "lmpc": make_lmpc, "nmpc": make_nmpc}


# ---------------------------------------------------------------- cost pieces
def test_hold_matrix_and_moves():
    cost = HorizonCost(MPCConfig(N1=2, N2=5, Nu=3))
    np.testing.assert_array_equal(cost.expand(np.array([1.0, 2.0, 3.0])), [1, 2, 3, 3, 3])
    np.testing.assert_allclose(cost.moves(np.array([1.0, 2.0, 4.0]), 0.5), [0.5, 1.0, 2.0])
    assert cost.reference(3.0).shape == (4,)
    np.testing.assert_array_equal(cost.reference(np.arange(5.0)), [1, 2, 3, 4])


def test_residual_form_equals_cost():
    cost = HorizonCost(MPCConfig(N1=2, N2=6, Nu=3, rho=0.3))
    rng = np.random.default_rng(1)
    v, yhat = rng.normal(size=3), rng.normal(size=6)
    r = cost.reference(0.7)
    e = cost.residuals(v, yhat, r, 0.2)
    assert e @ e == pytest.approx(cost.cost(v, yhat, r, 0.2))


@pytest.mark.parametrize("n", [1, 2, 4, 7])
def test_box_qp_matches_brute_force(n):
    from scipy.optimize import minimize

    rng = np.random.default_rng(n)
    for _ in range(20):
        L = rng.normal(size=(n, n))
        H = L @ L.T + 0.1 * np.eye(n)
        g = rng.normal(size=n) * 3
        lb, ub = -rng.uniform(0, 1, n), rng.uniform(0, 1, n)
        x = box_qp(H, g, lb, ub)

        def f(z, H=H, g=g):
            return 0.5 * z @ H @ z + g @ z, H @ z + g

        ref = minimize(f, np.zeros(n), jac=True, bounds=list(zip(lb, ub, strict=True)),
                       method="L-BFGS-B", options={"ftol": 1e-15, "gtol": 1e-12}).x
        assert np.all(x >= lb) and np.all(x <= ub)
        f = 0.5 * x @ H @ x + g @ x
        assert f <= 0.5 * ref @ H @ ref + g @ ref + 1e-9


# ------------------------------------------------------ gradients vs finite diff
@pytest.mark.parametrize("interpreted", [False, True], ids=["default", "interpreted"])
def test_rk4_horizon_matches_exact_plant_and_fd(interpreted, monkeypatch):
    if interpreted:  # the Python source of the kernel, whether or not numba compiles it
        monkeypatch.setattr(_rk4, "_horizon_kernel", lambda: _rk4._rk4_horizon_loops)
    rng = np.random.default_rng(0)
    u = rng.uniform(0, 4, 7)
    x0 = np.array([25.0, 21.0])
    y, dy = rk4_horizon(PLANT, x0, u, 0.2, 4)
    exact = PLANT.simulate(x0, u, 0.2)[1:, 1]
    np.testing.assert_allclose(y, exact, atol=1e-7)
    fd = fd_jacobian(lambda uu: rk4_horizon(PLANT, x0, uu, 0.2, 4)[0], u)
    np.testing.assert_allclose(dy, fd, atol=1e-8)
    assert np.allclose(np.triu(dy, 1), 0)


def test_tanh_model_jacobian_matches_fd():
    model = TanhNARX()
    u = np.array([1.0, 2.0, 0.5, 3.0, 1.5])
    _, dy = model.predict_horizon(np.array([21.0, 21.2]), np.array([1.0, 1.2]), u)
    fd = fd_jacobian(lambda uu: model.predict_horizon(
        np.array([21.0, 21.2]), np.array([1.0, 1.2]), uu)[0], u)
    np.testing.assert_allclose(dy, fd, atol=1e-8)


def _cost_functions(ctrl, r, u_prev):
    """J(v) with its gradient and the residuals with their Jacobian of a controller."""
    cost = ctrl._cost
    r_track = cost.reference(r)
    fun = ctrl._fun_grad(r_track, u_prev)

    def residuals(v):
        return cost.residuals(v, ctrl._predict(cost.expand(v))[0], r_track, u_prev)

    def jac(v):
        return cost.residual_jacobian(ctrl._predict(cost.expand(v))[1])

    return fun, residuals, jac


@pytest.mark.parametrize("which", ["nnmpc-arx", "nnmpc-tanh", "nmpc"])
@pytest.mark.parametrize("horizons", [(1, 7, 2), (2, 9, 4), (1, 5, 5)])
def test_cost_gradient_and_residual_jacobian_match_fd(which, horizons):
    N1, N2, Nu = horizons
    kw = {"N1": N1, "N2": N2, "Nu": Nu, "rho": 0.3}
    if which == "nmpc":
        ctrl = IdealNMPC(PLANT, NMPCConfig(**kw))
        ctrl.reset(y0=21.0, u0=1.3, x0=[27.0, 21.0])
        ctrl._x = np.array([27.0, 21.0])
    else:
        model = LinearARX() if which == "nnmpc-arx" else TanhNARX()
        ctrl = NNMPC(model, NNMPCConfig(**kw))
        ctrl.reset(y0=21.0, u0=1.3)
        ctrl._y_past[:] = [20.8, 21.0]
        ctrl._u_past[:] = [1.1, 1.3]
    fun, residuals, jac = _cost_functions(ctrl, 20.0, 1.3)
    v = np.linspace(0.7, 2.1, Nu)
    ctrl._cache_key = None
    J, grad = fun(v)
    np.testing.assert_allclose(grad, fd_jacobian(lambda z: fun(z)[0], v)[0], rtol=1e-6,
                               atol=1e-7)
    np.testing.assert_allclose(jac(v), fd_jacobian(residuals, v), rtol=1e-6, atol=1e-8)
    assert residuals(v) @ residuals(v) == pytest.approx(J)


def test_linear_mpc_predictions_and_cost_match_the_model():
    ctrl = make_lmpc(N1=2, N2=8, Nu=3)
    x = np.array([28.0, 21.2])
    sol = ctrl.plan(x, 1.1, 20.5, d=0.05)
    # simulate the linear model with the plan
    u_full = HorizonCost(ctrl.config).expand(sol.u)
    dx, y = x - ctrl.x_op, []
    for uk in u_full:
        dx = ctrl.A @ dx + ctrl.B * (uk - ctrl.u_op)
        y.append(ctrl.y_op + ctrl.C @ dx + 0.05)
    np.testing.assert_allclose(sol.y, y, atol=1e-10)
    cost = HorizonCost(ctrl.config)
    assert sol.cost == pytest.approx(cost.cost(sol.u, sol.y, cost.reference(20.5), 1.1),
                                     rel=1e-6)


# ---------------------------------------------------------- two paths that agree
def _linear_history(ctrl, n=6, seed=0):
    """A trajectory of the linear discrete model: ARX history and the final state."""
    rng = np.random.default_rng(seed)
    dx = np.array([2.0, -0.3])
    ys, us = [], []
    for _ in range(n):
        ys.append(ctrl.y_op + ctrl.C @ dx)
        u = rng.uniform(0.5, 1.5)
        us.append(u)
        dx = ctrl.A @ dx + ctrl.B * (u - ctrl.u_op)
    ys.append(ctrl.y_op + ctrl.C @ dx)
    return np.array(ys), np.array(us), ctrl.x_op + dx


@pytest.mark.parametrize("method", SCIPY_METHODS)
@pytest.mark.parametrize("r", [21.2, 19.0, 23.5])   # interior, lower bound, upper bound
def test_nnmpc_on_linear_model_agrees_with_linear_mpc(method, r):
    lmpc = make_lmpc(eps_abs=1e-9, eps_rel=1e-9)
    nnmpc = NNMPC(LinearARX(), NNMPCConfig(method=method, tol=1e-9, max_iter=200))
    ys, us, x = _linear_history(lmpc)
    ref = lmpc.plan(x, us[-1], r)
    sol = nnmpc.plan(ys, us, r)
    assert ref.success and sol.success
    np.testing.assert_allclose(sol.y, ref.y, atol=1e-4)
    assert sol.u[0] == pytest.approx(ref.u[0], abs=2e-4)
    assert sol.cost == pytest.approx(ref.cost, rel=1e-5, abs=1e-8)


def test_unconstrained_long_horizon_linear_mpc_approaches_lqr():
    N = 150
    ctrl = make_lmpc(N2=N, Nu=N, u_min=-1e3, u_max=1e3, eps_abs=1e-10, eps_rel=1e-10)
    # LQR on z = [dx; u(k-1) - u_op] with input du(k): cost sum (C dx)^2 + rho du^2
    A = np.block([[ctrl.A, ctrl.B[:, None]], [np.zeros((1, 2)), np.ones((1, 1))]])
    B = np.concatenate([ctrl.B, [1.0]])[:, None]
    Cz = np.concatenate([ctrl.C, [0.0]])[None, :]
    K, _, _ = control.dlqr(A, B, Cz.T @ Cz, np.array([[ctrl.config.rho]]))
    for dx, du_prev in ([0.5, 0.2], 0.0), ([-3.0, 0.4], 0.3), ([0.0, -0.5], -0.2):
        u_prev = ctrl.u_op + du_prev
        sol = ctrl.plan(ctrl.x_op + np.array(dx), u_prev, ctrl.y_op)
        lqr_move = -(K @ np.array([*dx, du_prev]))[0]
        assert sol.u[0] - u_prev == pytest.approx(lqr_move, rel=1e-3, abs=1e-5)


def test_preview_of_a_constant_reference_changes_nothing():
    for make in (make_nnmpc, make_lmpc, make_nmpc):
        a, b = make(), make()
        for c in (a, b):
            c.reset(y0=SS.Cb, u0=1.0, x0=SS.x)
        b.set_preview(np.full(7, 20.0))
        assert a.step(SS.Cb, 20.0, x=SS.x) == pytest.approx(b.step(SS.Cb, 20.0, x=SS.x),
                                                            abs=1e-6)


def test_preview_anticipates_a_setpoint_change():
    ctrl = make_nmpc()
    ctrl.reset(y0=SS.Cb, u0=1.0, x0=SS.x)
    ctrl.set_preview(np.r_[np.full(3, SS.Cb), np.full(4, 19.0)])
    assert ctrl.step(SS.Cb, SS.Cb, x=SS.x) < 1.0 - 1e-3
    with pytest.raises(ValueError, match="r_future"):
        ctrl.set_preview(np.zeros(3))


# -------------------------------------------------------- closed-loop figures
def test_ideal_nmpc_reproduces_peer_iae_on_steps():
    iae, tv, _, u = steps_loop(make_nmpc())
    assert iae == pytest.approx(47.29, rel=5e-3)
    assert tv == pytest.approx(17.65, rel=0.05)
    assert np.all((u >= 0) & (u <= 4))


class DriftingARX(LinearARX):
    """A linear model whose predictions drift by ``c`` per step (an equation error)."""

    def __init__(self, c, **kw):
        super().__init__(**kw)
        self.c = c

    def predict_horizon(self, y_past, u_past, u_future):
        y, dy = super().predict_horizon(y_past, u_past, u_future)
        return y + self.c * np.arange(1, len(u_future) + 1), dy


@pytest.mark.parametrize("c", [0.01, -0.02])
def test_nnmpc_one_step_bias_reduces_the_offset_of_a_drifting_model(c):
    offsets = {}
    for mode in ("none", "one-step"):
        ctrl = NNMPC(DriftingARX(c), NNMPCConfig(bias_correction=mode))
        _, _, y, u = steps_loop(ctrl, setpoints=(21.0,), hold=300)
        offsets[mode] = abs(y[-1] - 21.0)
        assert np.all((u >= 0) & (u <= 4))
    assert offsets["none"] > 0.02
    assert offsets["one-step"] < 0.9 * offsets["none"]


@pytest.mark.parametrize("gain", [0.7, 1.3])
def test_nnmpc_parallel_bias_is_offset_free_with_a_wrong_model(gain):
    # the linear model, 30 % off in gain, runs beside the nonlinear plant (IMC)
    ctrl = NNMPC(LinearARX(gain=gain), NNMPCConfig(bias_correction="parallel"))
    _, _, y, _ = steps_loop(ctrl, setpoints=(21.0, 20.0), hold=300)
    assert abs(y[299] - 21.0) < 2e-3 and abs(y[-1] - 20.0) < 5e-3


# ------------------------------------------------------------ bounds, failures
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("which", ["nnmpc", "nmpc"])
def test_bounds_and_move_limits_never_violated(method, which):
    du_max = 0.3
    ctrl = FACTORIES[which](method=method, du_max=du_max, u_min=0.2, u_max=3.0)
    _, _, _, u = steps_loop(ctrl, setpoints=(23.0, 17.0, 21.0), hold=25)
    assert np.all(u >= 0.2) and np.all(u <= 3.0)
    assert np.max(np.abs(np.diff(np.r_[1.0, u]))) <= du_max + 1e-9
    assert ctrl.n_failed == 0


def test_linear_mpc_bounds_and_move_limits():
    ctrl = make_lmpc(du_max=0.3, u_min=0.2, u_max=3.0)
    _, _, _, u = steps_loop(ctrl, setpoints=(23.0, 17.0, 21.0), hold=25)
    assert np.all(u >= 0.2 - 1e-9) and np.all(u <= 3.0 + 1e-9)
    assert np.max(np.abs(np.diff(np.r_[1.0, u]))) <= 0.3 + 1e-5
    assert ctrl.n_failed == 0


def test_slsqp_plan_respects_every_move_limit():
    ctrl = make_nnmpc(method="SLSQP", du_max=0.2, Nu=4)
    ys, us = np.full(2, SS.Cb), np.full(2, 1.0)
    sol = ctrl.plan(ys, us, 17.0)
    moves = np.diff(np.r_[1.0, sol.u])
    assert np.all(np.abs(moves) <= 0.2 + 1e-8)
    assert moves[-1] == pytest.approx(-0.2, abs=1e-6)   # the limit binds


def _break_solver(ctrl, monkeypatch, how):
    if isinstance(ctrl, LinearMPC):
        def solve(*args, **kwargs):
            if how == "raise":
                raise RuntimeError("injected")
            return QPResult(False, "injected failure", None, float("nan"), 1)

        monkeypatch.setattr(ctrl._qp, "solve", solve)
        return
    name = "_solve_" + ctrl.method.replace("-", "_").lower()

    def broken(*args):
        if how == "raise":
            raise RuntimeError("injected")
        v0 = args[0]
        return v0, False, 9, "injected failure", 1

    monkeypatch.setattr(ctrl, name, broken)


@pytest.mark.parametrize("which", sorted(FACTORIES))
@pytest.mark.parametrize("how", ["raise", "fail"])
def test_injected_solver_failure_is_survived_and_counted(which, how, monkeypatch):
    ctrl = FACTORIES[which]()
    ctrl.reset(y0=SS.Cb, u0=1.0, x0=SS.x)
    u_first = ctrl.step(SS.Cb, 19.0, x=SS.x)
    plan = ctrl._plan.copy()
    _break_solver(ctrl, monkeypatch, how)
    u = ctrl.step(SS.Cb, 19.0, x=SS.x)
    assert ctrl.n_failed == 1 and not ctrl.last_info.success
    assert u == pytest.approx(plan[1], abs=1e-8)       # the next move of the last plan
    for _ in range(3):
        u = ctrl.step(SS.Cb, 19.0, x=SS.x)
        assert 0.0 <= u <= 4.0
    assert ctrl.n_failed == 4
    assert u_first < 1.0
    ctrl.reset(y0=SS.Cb, u0=1.0, x0=SS.x)
    assert ctrl.n_failed == 0


@pytest.mark.parametrize("which", sorted(FACTORIES))
def test_injected_solver_failure_raises_under_strict(which, monkeypatch):
    ctrl = FACTORIES[which](strict=True)
    ctrl.reset(y0=SS.Cb, u0=1.0, x0=SS.x)
    ctrl.step(SS.Cb, 19.0, x=SS.x)
    _break_solver(ctrl, monkeypatch, "fail")
    with pytest.raises(ControllerError, match="failed"):
        ctrl.step(SS.Cb, 19.0, x=SS.x)


def test_linear_mpc_non_optimal_status_is_a_failed_step():
    ctrl = make_lmpc(max_iter=1)
    ctrl.reset(y0=SS.Cb, u0=1.0)
    u = ctrl.step(SS.Cb, 19.0)
    assert u == 1.0 and ctrl.n_failed == 1
    assert "user_limit" in ctrl.last_info.message


# ------------------------------------------------------------- protocol tests
@pytest.mark.parametrize("which", sorted(FACTORIES))
def test_protocol(which):
    ctrl = FACTORIES[which]()
    with pytest.raises(RuntimeError, match="reset"):
        ctrl.step(SS.Cb, 20.0, x=SS.x)
    ctrl.reset(y0=SS.Cb, u0=1.0, x0=SS.x)
    u = ctrl.step(SS.Cb, 20.0, x=SS.x)
    assert isinstance(u, float) and 0.0 <= u < 1.0
    info = ctrl.last_info
    assert info.success and info.status == 0 and np.isfinite(info.cost)
    assert info.solve_time > 0 and info.iterations >= 1
    # at the steady state with its own setpoint, the input stays put
    ctrl.reset(y0=SS.Cb, u0=1.0, x0=SS.x)
    assert ctrl.step(SS.Cb, SS.Cb, x=SS.x) == pytest.approx(1.0, abs=2e-3)
    assert repr(ctrl).startswith(type(ctrl).__name__)


def test_ideal_nmpc_needs_the_state():
    ctrl = make_nmpc()
    with pytest.raises(ValueError, match="x0"):
        ctrl.reset(y0=SS.Cb, u0=1.0)
    ctrl.reset(y0=SS.Cb, u0=1.0, x0=SS.x)
    with pytest.raises(ValueError, match="`x`"):
        ctrl.step(SS.Cb, 20.0)


def test_solution_summary():
    sol = make_nnmpc().plan(np.full(2, SS.Cb), np.ones(2), 20.0)
    assert "MPCSolution(u=[" in sol.summary()


# ----------------------------------------------------------------- bad settings
@pytest.mark.parametrize("cls", [MPCConfig, NNMPCConfig, LinearMPCConfig, NMPCConfig])
@pytest.mark.parametrize(("kw", "match"), [
    ({"N2": 0}, "`N2` must be an integer >= 1"),
    ({"N1": 3, "N2": 2, "Nu": 1}, "`N2` must be >= `N1`"),
    ({"Nu": 8}, "`Nu` must be <= `N2`"),
    ({"rho": -0.1}, "`rho` must be a finite number >= 0"),
    ({"u_min": 4.0, "u_max": 0.0}, "u_min < u_max"),
    ({"u_max": float("inf")}, "`u_max` must be a finite number"),
    ({"du_max": 0.0}, "`du_max` must be a finite number > 0"),
    ({"dt": -0.2}, "`dt` must be a finite number > 0"),
])
def test_bad_settings(cls, kw, match):
    with pytest.raises(ValueError, match=match):
        cls(**kw)


@pytest.mark.parametrize(("cls", "kw", "exc", "match"), [
    (NNMPCConfig, {"method": "BFGS"}, ValueError, "`method` must be one of"),
    (NMPCConfig, {"method": "lm"}, ValueError, "`method` must be one of"),
    (NNMPCConfig, {"N2": 7.0}, TypeError, "`N2` must be an integer"),
    (NNMPCConfig, {"tol": 0}, ValueError, "`tol`"),
    (NNMPCConfig, {"bias_correction": True}, ValueError, "`bias_correction` must be one of"),
    (NNMPCConfig, {"n_output_lags": 0}, ValueError, "`n_output_lags`"),
    (NMPCConfig, {"substeps": 0}, ValueError, "`substeps`"),
    (LinearMPCConfig, {"measurement_noise": 0.0}, ValueError, "`measurement_noise`"),
    (LinearMPCConfig, {"operating_input": -1.0}, ValueError, "`operating_input`"),
    (MPCConfig, {"strict": "yes"}, TypeError, "`strict` must be a bool"),
])
def test_bad_specific_settings(cls, kw, exc, match):
    with pytest.raises(exc, match=match):
        cls(**kw)


# the machine's bounds: a clear error naming the argument and its range, before any work
_RANGE = r"must be an integer 1 <= n <= {}.*; got {}"


@pytest.mark.parametrize("cls", [MPCConfig, NNMPCConfig, LinearMPCConfig, NMPCConfig])
@pytest.mark.parametrize(("kw", "match"), [
    ({"N1": 10**9, "N2": 10**9, "Nu": 1}, "`N1` " + _RANGE.format(1000, 10**9)),
    ({"N2": 1001}, "`N2` " + _RANGE.format(1000, 1001)),
    ({"N2": 10**12, "Nu": 10**12}, "`N2` " + _RANGE.format(1000, 10**12)),
    ({"N2": 1000, "Nu": 10**6}, "`Nu` " + _RANGE.format(1000, 10**6)),
])
def test_horizon_bounds(cls, kw, match):
    with pytest.raises(ValueError, match=match):
        cls(**kw)


@pytest.mark.parametrize(("cls", "kw", "match"), [
    (NNMPCConfig, {"max_iter": 100_001}, "`max_iter` " + _RANGE.format(100000, 100001)),
    (NMPCConfig, {"max_iter": 10**9}, "`max_iter` " + _RANGE.format(100000, 10**9)),
    (LinearMPCConfig, {"max_iter": 10**9}, "`max_iter` " + _RANGE.format(100000, 10**9)),
    (NNMPCConfig, {"matlab_iterations": 10**9},
     "`matlab_iterations` " + _RANGE.format(100000, 10**9)),
    (NMPCConfig, {"substeps": 10**6}, "`substeps` " + _RANGE.format(1000, 10**6)),
])
def test_iteration_bounds(cls, kw, match):
    with pytest.raises(ValueError, match=match):
        cls(**kw)


def test_largest_allowed_settings_are_accepted():
    assert MPCConfig(N1=1000, N2=1000, Nu=1000).N2 == 1000
    assert NNMPCConfig(max_iter=100_000, matlab_iterations=100_000).max_iter == 100_000
    assert NMPCConfig(substeps=1000, max_iter=100_000).substeps == 1000


class _OtherLags(LinearARX):
    n_output_lags = 3


class _NoInputHistory(LinearARX):
    n_input_history_ = 0   # fewer past inputs than its own lags read


@pytest.mark.parametrize(("model", "config", "exc", "match"), [
    (LinearARX(), NNMPCConfig(n_output_lags=3), ValueError, r"`model.n_output_lags` must be 3"),
    (_OtherLags(), NNMPCConfig(n_output_lags=2), ValueError, "`model.n_output_lags` must be 2"),
    (LinearARX(), NNMPCConfig(input_delay=1), ValueError, "`model.input_delay` must be 1"),
    (LinearARX(dt=0.1), NNMPCConfig(), ValueError, r"`model.dt_` must equal"),
    (object(), NNMPCConfig(), TypeError, "lacks"),
    (_NoInputHistory(), NNMPCConfig(), ValueError, r"`model.n_input_history_` must be an "
     r"integer >= n_input_lags \+ input_delay = 2; got 0"),
    (LinearARX(), MPCConfig(), TypeError, "`config` must be an NNMPCConfig"),
])
def test_bad_models(model, config, exc, match):
    with pytest.raises(exc, match=match):
        NNMPC(model, config)


@pytest.mark.parametrize(("factory", "exc", "match"), [
    (lambda: LinearMPC("plant"), TypeError, "`plant` must be a CSTR"),
    (lambda: IdealNMPC(PLANT, MPCConfig()), TypeError, "`config` must be an NMPCConfig"),
    (lambda: LinearMPC(PLANT, NNMPCConfig()), TypeError, "LinearMPCConfig"),
])
def test_bad_constructor_arguments(factory, exc, match):
    with pytest.raises(exc, match=match):
        factory()


def test_reset_validates_u0():
    ctrl = make_nnmpc()
    with pytest.raises(ValueError, match="`u0` must lie in"):
        ctrl.reset(y0=21.0, u0=5.0)


def test_plan_validates_histories():
    with pytest.raises(ValueError, match="at least 2"):
        make_nnmpc().plan(np.ones(1), np.ones(2), 20.0)
