"""What the receding-horizon controllers share: the plan they return and the step around it.

:class:`RecedingHorizonMixin` (every MPC, the linear one included) keeps the reference
preview and the fallback of a failed step, the next move of the shifted last plan.
:class:`PredictiveController` is the base of the nonlinear MPCs: each sample it bounds the
free moves, warm-starts from the shifted last plan and calls one of the optimisers of
:mod:`cstrctl.controllers._optimisers` on the cost of :mod:`cstrctl.controllers._cost`
with the subclass's predictions.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass

import numpy as np

from cstrctl._constants import METHODS
from cstrctl._threads import single_threaded_blas
from cstrctl.controllers._cost import HorizonCost
from cstrctl.controllers._optimisers import gauss_newton, l_bfgs_b, matlab, slsqp, trf
from cstrctl.controllers.base import Controller, StepInfo

__all__ = ["MPCSolution", "PredictiveController", "RecedingHorizonMixin"]

#: Methods that make no LAPACK call through SciPy's optimisers, only products and solves of
#: a few moves, far below OpenBLAS's threading thresholds: they run without the BLAS thread
#: limit, which costs about 20 us a solve (measured: the same p95 step time without it).
_OWN_LOOP_METHODS = ("gauss-newton",)


#: A first move within this fraction of the box's width from a bound counts as pinned
#: there (:meth:`PredictiveController._leave_bound`).
PINNED_BAND = 0.01


#: The other start's plan replaces a pinned one only below this fraction of its cost
#: (:meth:`PredictiveController._leave_bound`).
ESCAPE_RATIO = 0.75


@dataclass(kw_only=True)
class MPCSolution:
    """The optimal plan of one receding-horizon problem.

    Parameters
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
        """A one-line readable summary.

        Returns
        -------
        str
        """
        moves = ", ".join(f"{v:.4f}" for v in self.u)
        return (f"MPCSolution(u=[{moves}], cost={self.cost:.6g}, success={self.success}, "
                f"status={self.status}, iterations={self.iterations}, "
                f"message={self.message!r})")


class RecedingHorizonMixin:
    """What every MPC shares: the reference preview and the shifted-plan fallback."""

    _preview = None
    _plan = None
    _guard = None     # a PeakGuard, or None (peak_margin=None)
    _evidence = None  # a PeakEvidence gating the guard, or None (the guard always on)
    _offset = None  # a ParallelPlantOffset giving the guard's offset, or None
    _u_cap = None     # the guard's input limit for this step

    @property
    def n_setpoint_limited(self):
        """Steps since the last reset whose setpoint was above the reachable maximum the
        controller estimates and was limited to it (``peak_margin``)."""
        return 0 if self._guard is None else self._guard.n_limited

    @property
    def setpoint_limit(self):
        """The reachable maximum (minus the margin) the last step used (inf if none)."""
        return float("inf") if self._guard is None else self._guard.limit

    def _limit_reference(self, r, offset, engaged=True, y=None):
        """The setpoint limited to the guard's reachable maximum; sets the input cap.

        With a :class:`~cstrctl.controllers._reachable.PeakEvidence` (`_evidence`) and
        the measurement `y`, the guard engages only once the loop's data show it at or
        past the peak."""
        if self._guard is None:
            self._u_cap = None
            return r
        if self._evidence is not None and y is not None:
            engaged = self._evidence.update(np.max(r), y, self.u_last) and engaged
        r, self._u_cap = self._guard.apply(r, offset, engaged)
        return r

    def _reset_guard(self, u0=None):
        self._u_cap = None
        if self._guard is not None:
            self._guard.reset()
        if self._evidence is not None:
            self._evidence.reset()
        if self._offset is not None:
            self._offset.reset(u0)

    def _commit_guard(self, u):
        """Advance the parallel plant of the guard's offset (if any) by the applied `u`."""
        if self._offset is not None:
            self._offset.update(u)

    def set_preview(self, r_future):
        """Give the reference over the next step's horizon, ``r(k+1), ..., r(k+N2)``.

        Used once, by the next :meth:`step` (reference preview, off unless called).

        Parameters
        ----------
        r_future : array_like, shape (N2,)
            Future setpoints.

        Raises
        ------
        ValueError
            If `r_future` is not finite or not of shape (N2,).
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

    def _drop_step_inputs(self):
        """A bad sample: the preview was for its step only; the plan is kept."""
        self._preview = None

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

    Parameters
    ----------
    config : MPCConfig
        Horizons, weights and bounds.
    method : {'L-BFGS-B', 'SLSQP', 'trf', 'gauss-newton', 'matlab'}
        The optimiser (:mod:`cstrctl.controllers._optimisers`).
    max_iter : int
        Iteration limit (for ``'trf'``: evaluation limit).
    tol : float
        Tolerance on the moves (its square on the cost).
    matlab_iterations : int, default=2
        Iterations per sample of the ``'matlab'`` method.
    matlab_alpha : float, default=1e-3
        Stop threshold of the ``'matlab'`` method.

    Raises
    ------
    ValueError
        If `method` is not one of :data:`~cstrctl._constants.METHODS`.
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
        self._cache_key = None
        self._cache_pred = None
        self._context = None

    # --------------------------------------------------------------- helpers
    @abc.abstractmethod
    def _predict(self, u_full):
        """Predictions ``y(k+1..k+N2)`` (N2,) and ``dyhat/du`` (N2, N2) for the held inputs."""

    def _prepare(self):
        """Per-solve set-up of the predictions, before the optimiser's first :meth:`_predict`
        (what the past decides, the same for every plan of this solve); kept as
        :attr:`_context` while the solve runs. None by default."""
        return None

    def _predict_cached(self, v):
        # keyed by the plan's bytes: cheaper than np.array_equal on a few moves
        key = np.asarray(v, dtype=float).tobytes()
        if key == self._cache_key:
            return self._cache_pred
        pred = self._predict(self._cost.expand(v))
        self._cache_key = key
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
        if self._u_cap is not None:  # the peak guard's input limit, never below lb
            ub = np.maximum(np.minimum(ub, self._u_cap), lb)
        return lb, ub

    def _warm_start(self, u_prev, lb, ub):
        if self._plan is None:
            v0 = np.full(self.config.Nu, u_prev)
        else:
            v0 = np.concatenate([self._plan[1:], self._plan[-1:]])
        return np.minimum(np.maximum(v0, lb), ub)  # np.clip without its wrapper

    def _solve(self, r, u_prev):
        """Minimise the cost from the warm start (and, for a plan pinned at a bound, from
        the other bound: :meth:`_leave_bound`); returns an :class:`MPCSolution`."""
        self._cache_key = None
        self._context = self._prepare()
        try:
            cost = self._cost
            r_track = cost.reference(r)
            lb, ub = self._box(u_prev)
            found = self._minimise(self._warm_start(u_prev, lb, ub), r_track, u_prev, lb, ub)
            v, success, status, message, nit = self._leave_bound(found, r_track, u_prev,
                                                                 lb, ub)
            yhat, _ = self._predict_cached(v)
        finally:
            # the context holds this solve's past: no later prediction may read it
            self._context = self._cache_key = self._cache_pred = None
        J = cost.cost(v, yhat, r_track, u_prev)
        if not np.isfinite(J):
            success, status, message = False, -2, "non-finite cost"
        return MPCSolution(u=v, y=yhat, cost=J, success=bool(success), status=int(status),
                           message=message, iterations=int(nit))

    def _minimise(self, v0, r_track, u_prev, lb, ub):
        """The method's solve from `v0`: ``(v, success, status, message, iterations)``,
        `v` inside the box."""
        solver = getattr(self, "_solve_" + self.method.replace("-", "_").lower())
        if self.method in _OWN_LOOP_METHODS:
            v, success, status, message, nit = solver(v0, r_track, u_prev, lb, ub)
        else:
            with single_threaded_blas():
                v, success, status, message, nit = solver(v0, r_track, u_prev, lb, ub)
        return np.minimum(np.maximum(v, lb), ub), success, status, message, nit

    def _leave_bound(self, found, r_track, u_prev, lb, ub):
        """`found`, or a better plan from another start when its first move is pinned at
        a bound.

        A plan whose first move is on a bound can be a local minimum that a local solver
        does not leave: where the predicted output hardly responds to the input near
        that bound (a learned model's saturated units, or the plant's own dilution
        limit), the move penalty outweighs the small gain of stepping back, even with
        the output running past the setpoint. When the constant plan at the other bound
        costs less than `found`, it is solved from, and its plan replaces `found` if it
        costs less than :data:`ESCAPE_RATIO` of `found`'s: a model off the plant predicts
        small gains wrongly, and a jump across the input range on one (mismatch ``Cb1
        x1.1``, its output started far above the setpoint: 0.82 of the cost predicted at
        the other bound) cost that loop 7 % of its IAE. A first move off the bounds is
        kept as it is, without a prediction (the later moves are not judged: a later
        move on a bound is often the plan's way to the setpoint, and re-solving there
        moved a mismatched plant onto another equilibrium).
        """
        # the first move, the one applied: Python floats, cheaper than numpy calls
        x, a, b = float(found[0][0]), float(lb[0]), float(ub[0])
        at_upper = x >= b - PINNED_BAND * (b - a)
        at_lower = x <= a + PINNED_BAND * (b - a)
        if not (at_upper or at_lower):
            return found
        best, best_cost = found, self._plan_cost(found[0], r_track, u_prev)
        for start in ([lb] if at_upper else []) + ([ub] if at_lower else []):
            if not self._plan_cost(start, r_track, u_prev) < best_cost:
                continue
            other = self._minimise(start, r_track, u_prev, lb, ub)
            other_cost = self._plan_cost(other[0], r_track, u_prev)
            if other[1] and other_cost < ESCAPE_RATIO * best_cost:
                best, best_cost = other, other_cost
        return best

    def _plan_cost(self, v, r_track, u_prev):
        """The cost of the plan `v` (its prediction cached)."""
        yhat, _ = self._predict_cached(v)
        return self._cost.cost(v, yhat, r_track, u_prev)

    def _fun_grad(self, r_track, u_prev):
        cost = self._cost

        def fun(v):
            yhat, dy = self._predict_cached(v)
            return cost.cost_gradient(v, yhat, dy, r_track, u_prev)

        return fun

    # ------------------------------------------------------------- optimisers
    # one method per entry of METHODS, looked up by name in _solve (tests replace them)
    def _solve_l_bfgs_b(self, v0, r_track, u_prev, lb, ub):
        return l_bfgs_b(self._fun_grad(r_track, u_prev), v0, lb, ub, max_iter=self.max_iter,
                        tol=self.tol)

    def _solve_slsqp(self, v0, r_track, u_prev, lb, ub):
        return slsqp(self._fun_grad(r_track, u_prev), v0, lb, ub, cost=self._cost,
                     u_prev=u_prev, du_max=self.config.du_max, max_iter=self.max_iter,
                     tol=self.tol)

    def _solve_trf(self, v0, r_track, u_prev, lb, ub):
        cost = self._cost

        def fun(v):
            return cost.residuals(v, self._predict_cached(v)[0], r_track, u_prev)

        def jac(v):
            return cost.residual_jacobian(self._predict_cached(v)[1])

        return trf(fun, jac, v0, lb, ub, max_iter=self.max_iter, tol=self.tol)

    def _solve_gauss_newton(self, v0, r_track, u_prev, lb, ub):
        return gauss_newton(self._predict_cached, self._cost, r_track, u_prev, v0, lb, ub,
                            max_iter=self.max_iter, tol=self.tol)

    def _solve_matlab(self, v0, r_track, u_prev, lb, ub):
        return matlab(self._fun_grad(r_track, u_prev), v0, lb, ub,
                      iterations=self.matlab_iterations, alpha=self.matlab_alpha)
