"""Shared pieces of the model-predictive controllers: configuration, cost, solvers.

The cost of DESIGN.md section 2.4 over ``Nu`` free moves ``v = (u(k), ..., u(k+Nu-1))``,
inputs held after ``Nu``::

    J(v) = sum_{i=N1..N2} (r(k+i) - yhat(k+i))**2 + rho * sum_{j=0..Nu-1} du(k+j)**2,
    du(k+j) = v[j] - v[j-1],  v[-1] = u(k-1) (the last applied input).

Written as a residual vector ``e(v) = [r - yhat_sel, sqrt(rho) (D v - u(k-1) e_1)]`` so that
``J = e @ e``, with Jacobian ``de/dv = [-dyhat_sel/du @ M, sqrt(rho) D]`` where ``M``
(``N2 x Nu``) maps the free moves to the held input sequence and ``D`` takes differences.

Private module: the public configuration classes are re-exported by the controllers.
"""

from __future__ import annotations

import abc
import functools
import math
import numbers
from dataclasses import dataclass

import numpy as np

from cstrctl._validate import check_finite_positive, check_int
from cstrctl.controllers.base import Controller, StepInfo

__all__ = ["METHODS", "HorizonCost", "MPCConfig", "MPCSolution", "PredictiveController",
           "RecedingHorizonMixin", "box_qp"]

#: Optimisation methods of the nonlinear MPCs (NNMPC and ideal NMPC).
METHODS = ("L-BFGS-B", "SLSQP", "trf", "gauss-newton", "matlab")

@functools.cache
def _threadpools():
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def single_threaded_blas():
    """A context limiting BLAS to one thread (threadpoolctl, a declared dependency).

    SciPy's L-BFGS-B calls LAPACK on its tiny matrices; a multi-threaded OpenBLAS on a busy
    machine then spends milliseconds synchronising threads per call (measured: 24 ms
    instead of 0.4 ms per solve on two loaded cores). Limiting costs about 20 us.
    """
    return _threadpools().limit(limits=1, user_api="blas")


@dataclass(frozen=True, kw_only=True)
class MPCConfig:
    """Horizons, weights and bounds shared by every model-predictive controller.

    Parameters
    ----------
    N1 : int, default=1
        First predicted sample in the tracking term (``minimum_horizon``).
    N2 : int, default=7
        Last predicted sample in the tracking term (``prediction_horizon``).
    Nu : int, default=2
        Number of free moves (``control_horizon``); the input is held after ``Nu``.
    rho : float, default=0.05
        Weight of the squared input moves ``du``.
    u_min, u_max : float, default=0.0, 4.0
        Input bounds (l/s).
    du_max : float, optional
        Limit on each move ``|u(k+j) - u(k+j-1)|``; none by default.
    dt : float, default=0.2
        Sample time (s).
    strict : bool, default=False
        Raise :class:`~cstrctl.controllers.ControllerError` on a failed step instead of
        applying the fallback input.

    Raises
    ------
    ValueError
        If ``N1 < 1``, ``N2 < N1``, ``Nu < 1``, ``Nu > N2``, ``rho < 0``, the bounds are not
        ``u_min < u_max``, ``du_max <= 0`` or ``dt <= 0``.
    """

    N1: int = 1
    N2: int = 7
    Nu: int = 2
    rho: float = 0.05
    u_min: float = 0.0
    u_max: float = 4.0
    du_max: float | None = None
    dt: float = 0.2
    strict: bool = False

    def __post_init__(self):
        check_int("N1", self.N1, minimum=1)
        check_int("N2", self.N2, minimum=1)
        check_int("Nu", self.Nu, minimum=1)
        if self.N2 < self.N1:
            raise ValueError(f"`N2` must be >= `N1`; got N1={self.N1}, N2={self.N2}.")
        if self.Nu > self.N2:
            raise ValueError(f"`Nu` must be <= `N2`; got Nu={self.Nu}, N2={self.N2}.")
        check_finite_positive("rho", self.rho, allow_zero=True)
        for name in ("u_min", "u_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                    or not np.isfinite(value):
                raise ValueError(f"`{name}` must be a finite number; got {value!r}.")
        if not self.u_min < self.u_max:
            raise ValueError("input bounds must satisfy u_min < u_max; "
                             f"got u_min={self.u_min}, u_max={self.u_max}.")
        if self.du_max is not None:
            check_finite_positive("du_max", self.du_max)
        check_finite_positive("dt", self.dt)
        if not isinstance(self.strict, bool):
            raise TypeError(f"`strict` must be a bool; got {type(self.strict).__name__}.")


@dataclass(kw_only=True)
class MPCSolution:
    """The optimal plan of one receding-horizon problem.

    Attributes
    ----------
    u : ndarray, shape (Nu,)
        Free moves ``u(k), ..., u(k+Nu-1)``; ``u[0]`` is applied.
    y : ndarray, shape (N2,)
        Predicted outputs ``y(k+1), ..., y(k+N2)`` under the plan.
    cost : float
        Cost ``J`` of the plan.
    success : bool
        Whether the solver reported success.
    status : int
        Solver status code (0 = success).
    message : str
        Solver message.
    iterations : int
        Solver iterations (or model evaluations where the solver counts those).
    """

    u: np.ndarray
    y: np.ndarray
    cost: float
    success: bool = True
    status: int = 0
    message: str = ""
    iterations: int = 0

    def summary(self):
        """A one-line readable summary."""
        moves = ", ".join(f"{v:.4f}" for v in self.u)
        return (f"MPCSolution(u=[{moves}], cost={self.cost:.6g}, success={self.success}, "
                f"status={self.status}, iterations={self.iterations}, "
                f"message={self.message!r})")


class HorizonCost:
    """The cost ``J``, its gradient and its residual form for one configuration.

    Parameters
    ----------
    config : MPCConfig
        Horizons and weights.
    """

    def __init__(self, config):
        c = config
        self.config = c
        self.N1, self.N2, self.Nu = c.N1, c.N2, c.Nu
        self.rho = float(c.rho)
        self.sqrt_rho = math.sqrt(self.rho)
        # hold matrix: u_full = M @ v
        M = np.zeros((c.N2, c.Nu))
        for i in range(c.N2):
            M[i, min(i, c.Nu - 1)] = 1.0
        self.M = M
        self.sel = slice(c.N1 - 1, c.N2)
        self.n_track = c.N2 - c.N1 + 1
        D = np.eye(c.Nu) - np.eye(c.Nu, k=-1)
        self.D = D
        self.e1 = np.zeros(c.Nu)
        self.e1[0] = 1.0

    def expand(self, v):
        """The held input sequence ``u(k), ..., u(k+N2-1)`` from the free moves `v`."""
        return self.M @ v

    def reference(self, r):
        """The tracked reference ``r(k+N1), ..., r(k+N2)`` from a scalar or an (N2,) preview."""
        if np.ndim(r) == 0:
            return np.full(self.n_track, float(r))
        return np.asarray(r, dtype=float)[self.sel]

    def moves(self, v, u_prev):
        """The moves ``du(k), ..., du(k+Nu-1)``."""
        return self.D @ v - u_prev * self.e1

    def residuals(self, v, yhat, r_track, u_prev):
        """The residual vector ``e`` with ``J = e @ e``, shape (N2-N1+1+Nu,)."""
        return np.concatenate([r_track - yhat[self.sel], self.sqrt_rho * self.moves(v, u_prev)])

    def residual_jacobian(self, dyhat_du):
        """``de/dv`` from the prediction Jacobian ``dyhat/du`` (N2, N2), shape (n_res, Nu)."""
        return np.vstack([-(dyhat_du[self.sel] @ self.M), self.sqrt_rho * self.D])

    def cost(self, v, yhat, r_track, u_prev):
        """``J`` for the plan `v` with predictions `yhat`."""
        e = r_track - yhat[self.sel]
        du = self.moves(v, u_prev)
        return float(e @ e + self.rho * (du @ du))

    def cost_gradient(self, v, yhat, dyhat_du, r_track, u_prev):
        """``J`` and ``dJ/dv`` (Nu,)."""
        e = r_track - yhat[self.sel]
        du = self.moves(v, u_prev)
        J = float(e @ e + self.rho * (du @ du))
        grad = -2.0 * ((e @ dyhat_du[self.sel]) @ self.M) + 2.0 * self.rho * (self.D.T @ du)
        return J, grad


def box_qp(H, g, lb, ub, x0=None, max_iter=50):
    """Minimise ``0.5 x'Hx + g'x`` subject to ``lb <= x <= ub`` (H symmetric positive definite).

    A primal active-set method for the handful of variables of a move plan: the free
    variables solve the reduced Newton system, a blocked step adds a bound to the working
    set, and a bound with a multiplier of the wrong sign is released.

    Parameters
    ----------
    H : ndarray, shape (n, n)
        Positive-definite Hessian.
    g : ndarray, shape (n,)
        Linear term.
    lb, ub : ndarray, shape (n,)
        Bounds, ``lb <= ub``.
    x0 : ndarray, shape (n,), optional
        Feasible start (clipped into the bounds); the bound midpoint when omitted.
    max_iter : int, default=50
        Iteration limit.

    Returns
    -------
    ndarray, shape (n,)
        The minimiser (the last iterate if the limit was hit).
    """
    n = g.size
    x = np.clip((lb + ub) / 2 if x0 is None else x0, lb, ub)
    at_lb = x <= lb
    at_ub = (x >= ub) & ~at_lb
    for _ in range(max_iter):
        free = ~(at_lb | at_ub)
        grad = H @ x + g
        if free.any():
            step = np.zeros(n)
            Hf = H[np.ix_(free, free)]
            step[free] = -np.linalg.solve(Hf, grad[free])
            target = x + step
            if np.all(target[free] >= lb[free]) and np.all(target[free] <= ub[free]):
                x = target
            else:
                # largest feasible fraction of the step, then fix the blocking bound
                with np.errstate(divide="ignore", invalid="ignore"):
                    t_lb = np.where(step < 0, (lb - x) / step, np.inf)
                    t_ub = np.where(step > 0, (ub - x) / step, np.inf)
                t_all = np.minimum(t_lb, t_ub)
                t_all[~free] = np.inf
                j = int(np.argmin(t_all))
                t = max(0.0, min(1.0, float(t_all[j])))
                x = np.clip(x + t * step, lb, ub)
                if t_lb[j] <= t_ub[j]:
                    at_lb[j] = True
                    x[j] = lb[j]
                else:
                    at_ub[j] = True
                    x[j] = ub[j]
                continue
        grad = H @ x + g
        # multipliers: at a lower bound the gradient must be >= 0, at an upper bound <= 0
        wrong = np.where(at_lb, -grad, 0.0) + np.where(at_ub, grad, 0.0)
        j = int(np.argmax(wrong))
        if wrong[j] <= 1e-12 * (1.0 + np.abs(grad).max()):
            return x
        at_lb[j] = at_ub[j] = False
    return x


class RecedingHorizonMixin:
    """What every MPC shares: the reference preview and the shifted-plan fallback."""

    _preview = None
    _plan = None

    def set_preview(self, r_future):
        """Give the reference over the next step's horizon, ``r(k+1), ..., r(k+N2)``.

        Used once, by the next :meth:`step` (reference preview, off unless called).

        Parameters
        ----------
        r_future : array_like, shape (N2,)
            Future setpoints.
        """
        r_future = np.asarray(r_future, dtype=float)
        if r_future.shape != (self.config.N2,) or not np.all(np.isfinite(r_future)):
            raise ValueError(f"`r_future` must be a finite array of shape "
                             f"({self.config.N2},); got shape {r_future.shape}.")
        self._preview = r_future

    def _take_reference(self, r):
        if self._preview is not None:
            r_ref, self._preview = self._preview, None
            return r_ref
        return r

    @staticmethod
    def _info(solution):
        """The step diagnostics of an :class:`MPCSolution`."""
        return StepInfo(success=solution.success, status=solution.status,
                        message=solution.message, cost=solution.cost,
                        iterations=solution.iterations)

    def _fallback(self):
        """The next move of the shifted last plan (the last input when there is none)."""
        if self._plan is None:
            return self.u_last
        self._plan = np.concatenate([self._plan[1:], self._plan[-1:]])
        return float(self._plan[0])


class PredictiveController(RecedingHorizonMixin, Controller):
    """Base of the nonlinear MPCs: one prediction hook, every optimisation method.

    Subclasses set up their prediction state in :meth:`_compute` and implement
    :meth:`_predict` (held input sequence -> predictions and their Jacobian).
    """

    def __init__(self, config, method, *, max_iter, tol, matlab_iterations=2,
                 matlab_alpha=1e-3):
        if method not in METHODS:
            raise ValueError(f"`method` must be one of {METHODS}; got {method!r}.")
        super().__init__(dt=config.dt, u_min=config.u_min, u_max=config.u_max,
                         strict=config.strict)
        self.config = config
        self.method = method
        self.max_iter = max_iter
        self.tol = tol
        self.matlab_iterations = matlab_iterations
        self.matlab_alpha = matlab_alpha
        self._cost = HorizonCost(config)
        self._plan = None
        self._preview = None
        self._cache_v = None
        self._cache_pred = None

    # --------------------------------------------------------------- helpers
    @abc.abstractmethod
    def _predict(self, u_full):
        """Predictions ``y(k+1..k+N2)`` (N2,) and ``dyhat/du`` (N2, N2) for the held inputs."""

    def _predict_cached(self, v):
        if self._cache_v is not None and np.array_equal(v, self._cache_v):
            return self._cache_pred
        pred = self._predict(self._cost.expand(v))
        self._cache_v = np.array(v, dtype=float)
        self._cache_pred = pred
        return pred

    def _box(self, u_prev):
        """Bounds of the free moves; move limits enforced exactly on the first move and as
        the reachable band ``u_prev +- (j+1) du_max`` on the later ones."""
        c = self.config
        lb = np.full(c.Nu, float(c.u_min))
        ub = np.full(c.Nu, float(c.u_max))
        if c.du_max is not None:
            reach = c.du_max * np.arange(1, c.Nu + 1)
            lb = np.maximum(lb, u_prev - reach)
            ub = np.minimum(ub, u_prev + reach)
        return lb, ub

    def _warm_start(self, u_prev, lb, ub):
        if self._plan is None:
            v0 = np.full(self.config.Nu, u_prev)
        else:
            v0 = np.concatenate([self._plan[1:], self._plan[-1:]])
        return np.clip(v0, lb, ub)

    def _solve(self, r, u_prev):
        """Minimise the cost from the warm start; returns an :class:`MPCSolution`."""
        self._cache_v = None
        cost = self._cost
        r_track = cost.reference(r)
        lb, ub = self._box(u_prev)
        v0 = self._warm_start(u_prev, lb, ub)
        solver = getattr(self, "_solve_" + self.method.replace("-", "_").lower())
        with single_threaded_blas():
            v, success, status, message, nit = solver(v0, r_track, u_prev, lb, ub)
        v = np.clip(v, lb, ub)
        yhat, _ = self._predict_cached(v)
        J = cost.cost(v, yhat, r_track, u_prev)
        if not np.isfinite(J):
            success, status, message = False, -2, "non-finite cost"
        return MPCSolution(u=v, y=yhat, cost=J, success=bool(success), status=int(status),
                           message=message, iterations=int(nit))

    def _fun_grad(self, r_track, u_prev):
        cost = self._cost

        def fun(v):
            yhat, dy = self._predict_cached(v)
            return cost.cost_gradient(v, yhat, dy, r_track, u_prev)

        return fun

    def _solve_l_bfgs_b(self, v0, r_track, u_prev, lb, ub):
        from scipy.optimize import minimize

        res = minimize(self._fun_grad(r_track, u_prev), v0, jac=True, method="L-BFGS-B",
                       bounds=list(zip(lb, ub, strict=True)),
                       options={"maxiter": self.max_iter, "ftol": self.tol ** 2,
                                "gtol": self.tol})
        return res.x, res.success, res.status, str(res.message), res.nit

    def _solve_slsqp(self, v0, r_track, u_prev, lb, ub):
        from scipy.optimize import minimize

        c = self.config
        constraints = ()
        if c.du_max is not None:
            D, e1 = self._cost.D, self._cost.e1
            constraints = (
                {"type": "ineq", "fun": lambda v: c.du_max - (D @ v - u_prev * e1),
                 "jac": lambda v: -D},
                {"type": "ineq", "fun": lambda v: c.du_max + (D @ v - u_prev * e1),
                 "jac": lambda v: D},
            )
        res = minimize(self._fun_grad(r_track, u_prev), v0, jac=True, method="SLSQP",
                       bounds=list(zip(lb, ub, strict=True)), constraints=constraints,
                       options={"maxiter": self.max_iter, "ftol": self.tol ** 2})
        return res.x, res.success, res.status, str(res.message), res.nit

    def _solve_trf(self, v0, r_track, u_prev, lb, ub):
        from scipy.optimize import least_squares

        cost = self._cost

        def fun(v):
            return cost.residuals(v, self._predict_cached(v)[0], r_track, u_prev)

        def jac(v):
            return cost.residual_jacobian(self._predict_cached(v)[1])

        res = least_squares(fun, v0, jac=jac, bounds=(lb, ub), method="trf",
                            ftol=max(self.tol ** 2, 1e-15), xtol=self.tol,
                            gtol=max(self.tol ** 2, 1e-15),
                            max_nfev=self.max_iter)
        # status 0 = evaluation limit; > 0 converged
        return res.x, res.status > 0, 0 if res.status > 0 else 1, str(res.message), res.nfev

    def _solve_gauss_newton(self, v0, r_track, u_prev, lb, ub):
        """Bounded Levenberg-Marquardt (Gauss-Newton with adaptive damping, as in Norgaard's
        NNCTRL), each step a box-constrained quadratic program in the Nu moves."""
        cost = self._cost
        v = v0
        yhat, dy = self._predict_cached(v)
        e = cost.residuals(v, yhat, r_track, u_prev)
        J = float(e @ e)
        lam = 1e-3
        eye = np.eye(v.size)
        Jac = cost.residual_jacobian(dy)
        for it in range(1, self.max_iter + 1):
            H = Jac.T @ Jac
            g = Jac.T @ e
            scale = np.trace(H) / v.size + 1e-12
            while True:
                step = box_qp(H + lam * scale * eye, g, lb - v, ub - v, x0=np.zeros(v.size))
                v_new = np.clip(v + step, lb, ub)
                step = v_new - v
                yhat_new, dy_new = self._predict_cached(v_new)
                e_new = cost.residuals(v_new, yhat_new, r_track, u_prev)
                J_new = float(e_new @ e_new)
                if J_new <= J or lam > 1e8:
                    break
                lam *= 10.0
            if J_new > J:
                return v, True, 0, "no further decrease", it
            # gain ratio: actual over predicted decrease of the Gauss-Newton model
            predicted = -(2.0 * (g @ step) + step @ H @ step)
            ratio = (J - J_new) / predicted if predicted > 0 else 0.0
            if ratio > 0.75:
                lam = max(lam / 3.0, 1e-9)
            elif ratio < 0.25:
                lam *= 2.0
            J_old = J
            v, e, J, dy = v_new, e_new, J_new, dy_new
            # first-order optimality on the box: the projected gradient step vanishes
            Jac = cost.residual_jacobian(dy)
            grad = 2.0 * (Jac.T @ e)
            projected = np.clip(v - grad, lb, ub) - v
            converged = (np.max(np.abs(step)) <= self.tol
                         or np.max(np.abs(projected)) <= self.tol * (1.0 + J)
                         or J_old - J <= self.tol ** 2 * max(1.0, J_old))
            if converged:
                return v, True, 0, "converged", it
        return v, False, 1, "iteration limit reached", self.max_iter

    def _solve_matlab(self, v0, r_track, u_prev, lb, ub):
        """MATLAB's predictive-control optimiser: BFGS from the identity inverse Hessian,
        backtracking line search with the controls clipped to the bounds, a fixed number of
        iterations per sample, stop when the squared move is below ``alpha**2``."""
        fun = self._fun_grad(r_track, u_prev)
        v = v0
        J, g = fun(v)
        B = np.eye(v.size)
        nit = 0
        for _ in range(self.matlab_iterations):
            nit += 1
            d = -B @ g
            slope = float(d @ g)
            if slope > 0:
                B = np.eye(v.size)
                d = -g
                slope = float(d @ g)
            v_new, J_new, g_new = self._backtrack(fun, v, J, d, slope, lb, ub)
            dv = v_new - v
            v, g_old, J, g = v_new, g, J_new, g_new
            if dv @ dv < self.matlab_alpha ** 2:
                break
            dg = g - g_old
            curv = float(dv @ dg)
            if curv <= 1e-14:
                continue
            Bdg = B @ dg
            B = (B + (np.outer(dv - Bdg, dv) + np.outer(dv, dv - Bdg)) / curv
                 - float((dv - Bdg) @ dg) * np.outer(dv, dv) / curv ** 2)
        return v, True, 0, "fixed iteration count", nit

    def _backtrack(self, fun, v, J, d, slope, lb, ub, c1=1e-3, max_halvings=12):
        """Backtracking (quadratic interpolation) along `d`, trial points clipped."""
        lam = 1.0
        for _ in range(max_halvings):
            trial = np.clip(v + lam * d, lb, ub)
            J_trial, g_trial = fun(trial)
            if J_trial <= J + c1 * lam * slope:
                return trial, J_trial, g_trial
            denom = 2.0 * (J_trial - J - lam * slope)
            lam_q = -slope * lam ** 2 / denom if denom > 0 else 0.5 * lam
            lam = min(0.5 * lam, max(0.1 * lam, lam_q))
        return v, J, fun(v)[1]
