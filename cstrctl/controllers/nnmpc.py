"""Neural-network model predictive control (NNMPC) with a NARX prediction model.

The controller sees only the measured output and its own past inputs. Each sample it
minimises the cost of docs/design.md section 2.4 (see :class:`MPCConfig`) over ``Nu`` free
moves, with the model predicting recursively from the measured past outputs
(``predict_horizon`` of the NARX contract, which also returns the analytic Jacobian of
the predictions with respect to the planned inputs). The output-bias corrections are the
estimators of :mod:`cstrctl.controllers.estimators`.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from cstrctl._constants import BIAS_CORRECTIONS, DEFAULT_METHOD, METHODS
from cstrctl._validate import as_float_array, check_finite_positive, check_int
from cstrctl.controllers._gn_kernel import STATUS_MESSAGES, gauss_newton_kernel
from cstrctl.controllers._history import push
from cstrctl.controllers._reachable import (
    INPUT_LAG_TIME,
    MODEL_MAP_START,
    MODEL_OFFSET_TIME,
    PEAK_INPUT_BAND,
    PeakGuard,
)
from cstrctl.controllers._receding import PredictiveController
from cstrctl.controllers.config import MAX_ITER, MPCConfig
from cstrctl.controllers.estimators import (
    NoBias,
    bias_estimator,
    random_walk_gains,
    trend_gains,
)

__all__ = ["NNMPC", "NNMPCConfig"]

_LAGS = ("n_output_lags", "n_input_lags", "input_delay")


@dataclass(frozen=True, kw_only=True)
class NNMPCConfig(MPCConfig):
    """Settings of :class:`NNMPC` (the fields of :class:`MPCConfig` plus these).

    Parameters
    ----------
    N1, N2, Nu : int, default=1, 7, 2
        Horizons, as in :class:`~cstrctl.controllers.MPCConfig`.
    rho, u_min, u_max, du_max, dt : float, default=0.05, 0.0, 4.0, None, 0.2
        Move weight, input bounds, move limit and sample time, as in
        :class:`~cstrctl.controllers.MPCConfig`.
    strict : bool, default=False
        Raise on a failed step instead of applying the fallback input.
    peak_margin : float or None, default=0.05
        Safe near the peak: a setpoint above the reachable maximum the controller
        estimates (its model's steady-state map's peak plus its disturbance estimate) is
        limited to that maximum minus `peak_margin` (mol/l), and the input to the map's
        peak input while it is limited
        (:class:`~cstrctl.controllers._reachable.PeakGuard`); it engages once the lagged
        input nears the model's peak input. None turns the guard off.
    method : str, default='gauss-newton'
        The optimiser:

        - ``'L-BFGS-B'``: bounded quasi-Newton (``scipy.optimize.minimize``), analytic
          gradient.
        - ``'SLSQP'``: sequential quadratic programming (``scipy.optimize.minimize``); the
          only method that enforces ``du_max`` on every planned move (the others enforce
          it on the applied first move).
        - ``'trf'``: bounded trust-region least squares (``scipy.optimize.least_squares``)
          on the residual vector, analytic Jacobian.
        - ``'gauss-newton'`` (default): bounded Levenberg-Marquardt written for the few
          moves of a plan (as in Norgaard's NNCTRL), each step a small box-constrained
          QP, damping adapted by the gain ratio; no SciPy call overhead, so the fastest
          converged method (same plans as the SciPy methods to their tolerances).
        - ``'matlab'``: MATLAB's toolbox optimiser: BFGS from the identity inverse Hessian,
          backtracking line search with the controls clipped to the bounds,
          ``matlab_iterations`` iterations per sample.
    max_iter : int, default=200
        Iteration limit (for ``'trf'``: evaluation limit), at most
        :data:`~cstrctl.controllers.config.MAX_ITER`.
    tol : float, default=1e-6
        Tolerance on the moves (its square on the cost).
    bias_correction : str, default='input-kalman'
        Output-bias (disturbance) correction, a constant ``d`` added to every prediction
        (the estimators of :mod:`cstrctl.controllers.estimators`), one of ``'none'``,
        ``'one-step'``, ``'parallel'``, ``'kalman'`` and ``'input-kalman'``:

        - ``'none'``: predictions start from the measured outputs (MATLAB's toolbox).
        - ``'one-step'``: ``d = y(k) - yhat(k | k-1)``, the measured output minus the
          model's one-step prediction of it made at the last sample; predictions still
          start from the measured outputs. It removes a constant one-step error but not
          an error that grows along the recursion, so some offset can remain.
        - ``'parallel'``: internal-model control: the model runs in free run beside the
          plant on the applied inputs, predictions start from the model's own outputs,
          and ``d = y(k) - y_model(k)``. Offset-free at any steady state the model
          reaches, whatever its gain error; needs a model that is stable in free run.
        - ``'kalman'``: the model in free run as with ``'parallel'``, its newest output
          and ``d`` corrected each sample by a steady-state Kalman filter of the
          measurement noise (:class:`~cstrctl.controllers.estimators.ModelKalmanFilter`):
          predictions start from the filtered model outputs, so measurement noise reaches
          the plans only through the filter's gains; offset-free as ``'parallel'``.
        - ``'input-kalman'``: ``'kalman'`` plus an input disturbance ``d_u`` the model runs
          on (``u + d_u``), estimated from the innovation's drift
          (:class:`~cstrctl.controllers.estimators.InputDisturbanceFilter`): the
          predictions carry a disturbance through the model's dynamics instead of holding
          the present offset.
    state_noise : float, default=1e-4
        ``'kalman'``: variance per sample of the random walk of the correction of the
        model's output.
    disturbance_noise : float, default=1e-3
        ``'kalman'``: variance per sample of the random-walk output disturbance ``d``;
        larger tracks model error faster.
    measurement_noise : float, default=4e-4
        ``'kalman'``: variance of the measurement noise (``sigma = 0.02`` by default).
    input_disturbance_noise : float, default=1e-6
        ``'input-kalman'``: variance per sample ((mol/l)^2) of the random walk of the
        output drift ``b d_u`` the input disturbance causes (``b`` the model's one-step
        sensitivity); 0 makes ``'input-kalman'`` the ``'kalman'`` filter.
    input_disturbance_time : float, optional
        ``'input-kalman'``: time constant (s) with which the input disturbance decays, so
        that a lasting offset ends in ``d`` (what the peak guard's reachable maximum
        adds); None keeps it.
    matlab_iterations : int, default=2
        Iterations per sample of the ``'matlab'`` method, at most
        :data:`~cstrctl.controllers.config.MAX_ITER`.
    matlab_alpha : float, default=1e-3
        The ``'matlab'`` method stops when the squared change of the plan is below
        ``matlab_alpha**2``.
    n_output_lags, n_input_lags, input_delay : int, optional
        Lags the model must have (checked against the model when given).
    """

    peak_margin: float | None = 0.05
    method: str = DEFAULT_METHOD
    max_iter: int = 200
    tol: float = 1e-6
    bias_correction: str = "input-kalman"
    state_noise: float = 1e-4
    disturbance_noise: float = 1e-3
    measurement_noise: float = 4e-4
    input_disturbance_noise: float = 1e-6
    input_disturbance_time: float | None = None
    matlab_iterations: int = 2
    matlab_alpha: float = 1e-3
    n_output_lags: int | None = None
    n_input_lags: int | None = None
    input_delay: int | None = None

    def __post_init__(self):
        super().__post_init__()
        if self.peak_margin is not None:
            check_finite_positive("peak_margin", self.peak_margin, allow_zero=True)
        if self.method not in METHODS:
            raise ValueError(f"`method` must be one of {METHODS}; got {self.method!r}.")
        check_int("max_iter", self.max_iter, minimum=1, maximum=MAX_ITER)
        check_finite_positive("tol", self.tol)
        check_int("matlab_iterations", self.matlab_iterations, minimum=1, maximum=MAX_ITER)
        check_finite_positive("matlab_alpha", self.matlab_alpha)
        for name in ("state_noise", "disturbance_noise", "measurement_noise",
                     "input_disturbance_noise"):
            check_finite_positive(name, getattr(self, name),
                                  allow_zero=name in ("state_noise", "input_disturbance_noise"))
        if self.input_disturbance_time is not None:
            check_finite_positive("input_disturbance_time", self.input_disturbance_time)
        if self.bias_correction not in BIAS_CORRECTIONS:
            raise ValueError(f"`bias_correction` must be one of {BIAS_CORRECTIONS}; got "
                             f"{self.bias_correction!r}.")
        for name in _LAGS:
            if getattr(self, name) is not None:
                check_int(name, getattr(self, name), minimum=0 if name == "input_delay" else 1)


def _check_model(model, config):
    missing = [a for a in ("dt_", *_LAGS, "predict_horizon") if not hasattr(model, a)]
    if missing:
        raise TypeError(f"`model` must provide dt_, n_output_lags, n_input_lags, input_delay "
                        f"and predict_horizon (a fitted NARX model); {type(model).__name__} "
                        f"lacks {missing}.")
    lags = {}
    for name in _LAGS:
        value = getattr(model, name)
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < (
                0 if name == "input_delay" else 1):
            raise ValueError(f"`model.{name}` must be an integer >= "
                             f"{0 if name == 'input_delay' else 1}; got {value!r}.")
        expected = getattr(config, name)
        if expected is not None and expected != value:
            raise ValueError(f"`model.{name}` must be {expected} (set in the config); "
                             f"got {value}.")
        lags[name] = int(value)
    # past inputs the model reads (long with block-averaged input memory)
    minimum = lags["n_input_lags"] + lags["input_delay"]
    n_hist = getattr(model, "n_input_history_", minimum)
    if isinstance(n_hist, bool) or not isinstance(n_hist, numbers.Integral) \
            or n_hist < minimum:
        raise ValueError(f"`model.n_input_history_` must be an integer >= n_input_lags + "
                         f"input_delay = {minimum}; got {n_hist!r}.")
    lags["n_input_history"] = int(n_hist)
    dt = float(model.dt_)
    if not np.isclose(dt, config.dt, rtol=1e-9, atol=0.0):
        raise ValueError(f"`model.dt_` must equal the controller's sample time dt={config.dt}; "
                         f"got {dt}.")
    return lags


class NNMPC(PredictiveController):
    """Model predictive control with a NARX model, from the measured output alone.

    Parameters
    ----------
    model : NARXModel or compatible
        A fitted model with ``dt_``, ``n_output_lags``, ``n_input_lags``, ``input_delay``
        and ``predict_horizon(y_past, u_past, u_future) -> (yhat, dyhat_du)``; if it also
        has ``prepare_horizon(y_past, u_past, N)`` (as :class:`~cstrctl.narx.NARXModel`),
        the controller prepares once per step and predicts every plan of the step from
        that context.
    config : NNMPCConfig, optional
        Horizons, weights, bounds and solver; defaults (N1=1, N2=7, Nu=2, rho=0.05,
        ``0 <= u <= 4``, bounded Gauss-Newton) if omitted.

    Raises
    ------
    TypeError
        If `model` lacks the contract's attributes or `config` is not an NNMPCConfig.
    ValueError
        If the model's sample time differs from ``config.dt`` or its lags differ from
        those the config requires.

    Notes
    -----
    The gradient ``dJ/dv = -2 (dyhat/du M)^T (r - yhat) + 2 rho D^T du`` uses the model's
    analytic prediction Jacobian (a forward recursion through the predictions, as in
    MATLAB's toolbox); the least-squares methods use the residual Jacobian
    ``[-dyhat/du M; sqrt(rho) D]``. The solver is warm-started from the last plan shifted by
    one sample; a failed step applies the next move of that plan. The history of past
    outputs and inputs starts at ``y0`` and ``u0`` (a steady state) on :meth:`reset`.
    With numba installed (the ``fast`` extra) and a NARXModel, the ``'gauss-newton'``
    solve runs compiled in one call (:mod:`cstrctl.controllers._gn_kernel`, the same
    iterations as the Python optimiser).

    References
    ----------
    M. Norgaard, O. Ravn, N. K. Poulsen, L. K. Hansen, *Neural Networks for Modelling and
    Control of Dynamic Systems*, Springer, 2000 (NNCTRL toolbox).
    """

    name = "NNMPC"

    def __init__(self, model, config=None):
        config = NNMPCConfig() if config is None else config
        if not isinstance(config, NNMPCConfig):
            raise TypeError(f"`config` must be an NNMPCConfig; got {type(config).__name__}.")
        lags = _check_model(model, config)
        super().__init__(config, config.method, max_iter=config.max_iter, tol=config.tol,
                         matlab_iterations=config.matlab_iterations,
                         matlab_alpha=config.matlab_alpha)
        self.model = model
        self._na = lags["n_output_lags"]
        self._nu_hist = lags["n_input_history"]
        self._y_past = None     # measured outputs, most recent last
        self._u_past = None
        # the output-bias correction d added to the predictions, and where they start
        if config.bias_correction == "input-kalman":
            gains = trend_gains(config.state_noise, config.input_disturbance_noise,
                                config.disturbance_noise, config.measurement_noise)
        else:
            gains = random_walk_gains(config.state_noise, config.disturbance_noise,
                                      config.measurement_noise)
        retention = (1.0 if config.input_disturbance_time is None
                     else float(np.exp(-config.dt / config.input_disturbance_time)))
        self._estimator = bias_estimator(config.bias_correction, model, self._na, gains,
                                         n_input_history=self._nu_hist, retention=retention)
        self._step_context = None  # the solve's context of this sample, for the estimate
        self._guard = None
        if config.peak_margin is not None:
            # the model's own steady-state map, its peak on the branch of the nominal
            # operating point; none for a model without two stable steady states on the
            # input range
            self._guard = PeakGuard.from_model(model, config.u_min, config.u_max,
                                               MODEL_MAP_START[1], config.peak_margin,
                                               dt=config.dt, offset_time=MODEL_OFFSET_TIME,
                                               u_start=MODEL_MAP_START[0])
        self._lag = 1.0 - float(np.exp(-config.dt / INPUT_LAG_TIME))
        self._u_lagged = None
        if config.method == "gauss-newton" and hasattr(model, "prepare_horizon"):
            gauss_newton_kernel()  # compiled or loaded now, not in the first step

    def __repr__(self):
        return f"NNMPC(model={type(self.model).__name__}, config={self.config!r})"

    @property
    def bias(self):
        """The current output-bias estimate ``d`` (0 unless ``bias_correction``)."""
        return self._estimator.bias

    def _reset(self, y0, u0, x0):
        self._y_past = np.full(self._na, y0)
        self._u_past = np.full(self._nu_hist, u0)
        self._plan = None
        self._preview = None
        self._estimator.reset(y0, u0)
        self._reset_guard()
        self._latched = (None, False, False)    # setpoint, engaged, limited
        self._u_lagged = float(u0)

    def _prepare(self):
        # the past inputs' part of the predictions, once per solve (see
        # NARXModel.prepare_horizon); a model without it predicts from scratch every time
        prepare = getattr(self.model, "prepare_horizon", None)
        if prepare is None:
            return None
        self._step_context = prepare(self._estimator.start(self._y_past),
                                     self._estimator.inputs(self._u_past), self.config.N2)
        return self._step_context

    def _solve_gauss_newton(self, v0, r_track, u_prev, lb, ub):
        # the whole solve compiled when numba is installed and the model is a NARXModel
        # (cstrctl/controllers/_gn_kernel.py: the same iterations as the Python optimiser)
        kernel = gauss_newton_kernel()
        arguments = getattr(self._context, "kernel_arguments", None)
        if kernel is None or arguments is None:
            return super()._solve_gauss_newton(v0, r_track, u_prev, lb, ub)
        cost = self._cost
        # the kernel predicts from the model's inputs: plan in them (u + d_u), the same
        # cost, since the moves and the box shift together
        shift = float(self._estimator.input_offset)
        v, code, nit, yhat, dy = kernel(
            *arguments(), float(self._estimator.bias), cost.N1, cost.sqrt_rho,
            np.asarray(r_track, dtype=float), float(u_prev) + shift, v0 + shift,
            lb + shift, ub + shift, self.max_iter, self.tol)
        v = v - shift
        # the predictions of the plan, for _solve's final look-up
        self._cache_key, self._cache_pred = v.tobytes(), (yhat, dy)
        success, status, message = STATUS_MESSAGES[code]
        return v, success, status, message, nit

    def _predict(self, u_full):
        estimator = self._estimator
        if estimator.input_offset:
            u_full = u_full + estimator.input_offset
        if self._context is not None:
            yhat, dy = self._context.predict(u_full)
        else:
            yhat, dy = self.model.predict_horizon(estimator.start(self._y_past),
                                                  estimator.inputs(self._u_past), u_full)
        if estimator.bias:
            yhat = yhat + estimator.bias
        return yhat, dy

    def plan(self, y_past, u_past, r):
        """Solve the receding-horizon problem from given histories (controller state kept).

        Parameters
        ----------
        y_past : array_like, shape (n,)
            Measured outputs, most recent last (``y(k)``), ``n >= n_output_lags``.
        u_past : array_like, shape (m,)
            Past inputs, most recent last (``u(k-1)``, also the reference of the first
            move), ``m >= n_input_history_`` (``n_input_lags + input_delay`` for a model
            without that attribute).
        r : float or array_like, shape (N2,)
            Setpoint (held) or its preview ``r(k+1), ..., r(k+N2)``.

        Returns
        -------
        MPCSolution
        """
        y_past = as_float_array("y_past", y_past, shape=(None,))
        u_past = as_float_array("u_past", u_past, shape=(None,))
        if y_past.size < self._na or u_past.size < self._nu_hist:
            raise ValueError(f"`y_past` and `u_past` need at least {self._na} and "
                             f"{self._nu_hist} samples; got {y_past.size} and "
                             f"{u_past.size}.")
        saved = (self._y_past, self._u_past, self._plan, self._estimator, self._step_context)
        # predictions from the given histories, without a bias
        self._y_past, self._u_past, self._plan, self._estimator = y_past, u_past, None, NoBias()
        try:
            return self._solve(r, float(u_past[-1]))
        finally:
            (self._y_past, self._u_past, self._plan, self._estimator,
             self._step_context) = saved

    def _compute(self, y_measured, r, x):
        self._step_context = None   # set by this sample's solve (_prepare), read by _commit
        self._estimator.correct(y_measured)
        push(self._y_past, y_measured)
        # the model's map plus the disturbance estimate of a free-run estimator
        # ('parallel', 'kalman'); 'none' and 'one-step' keep the model's map as it is
        offset = self._estimator.bias if self._estimator.offsets_the_model else 0.0
        # the guard reads the model's map at the applied inputs, whatever the input
        # disturbance (a transient d_u that moved the peak input engaged and latched it
        # at setpoints the plant reaches)
        engaged = (self._guard is not None
                   and self._u_lagged >= self._guard.u_peak - PEAK_INPUT_BAND)
        r = self._take_reference(r)
        # once engaged, and once limited, the guard stays so until the setpoint changes:
        # its switches move the input, which moves the lagged input and the disturbance
        # estimate they depend on (released and re-applied every few steps, they drove
        # the input from bound to bound)
        setpoint = float(np.max(r))
        if setpoint != self._latched[0]:
            self._latched = (setpoint, False, False)
        engaged = engaged or self._latched[1]
        r = self._limit_reference(r, offset, engaged)
        if self._u_cap is None and self._latched[2]:
            self._u_cap = self._guard.u_peak
        self._latched = (setpoint, engaged, self._u_cap is not None)
        solution = self._solve(r, self.u_last)
        self._u_cap = None
        if solution.success:
            self._plan = solution.u
        return float(solution.u[0]), self._info(solution)

    def _commit(self, u):
        # the solve's context holds the past the estimate's one-step prediction starts
        # from (the same histories, nothing changed since): not prepared again
        self._estimator.predict(self._y_past, self._u_past, u, self._step_context)
        push(self._u_past, u)
        self._u_lagged += self._lag * (u - self._u_lagged)
