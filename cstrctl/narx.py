"""Neural NARX identification: lag embedding, an MLP refined by Levenberg-Marquardt,
one-step / k-step / free-run prediction and the derivatives a predictive controller needs.

Lag convention (fixed, shared with :mod:`cstrctl.validation` and the controllers)::

    y(t+1) = f(y(t), ..., y(t-na+1), u(t-nk), ..., u(t-nk-nb+1))

with ``na = n_output_lags``, ``nb = n_input_lags``, ``nk = input_delay`` (the paper:
2, 2, 0). Data convention: ``y[k] = Cb(k dt)`` and ``u[k]`` is held over
``[k dt, (k+1) dt)``, so ``y[k+1]`` depends on ``u[k]``.

Two layers:

- :class:`NARXRegressor`, a scikit-learn regressor on a plain regressor matrix: a
  one-hidden-layer network, first fitted by :class:`sklearn.neural_network.MLPRegressor`
  (L-BFGS), then refined from the same weights by Levenberg-Marquardt
  (:func:`scipy.optimize.least_squares`, ``method='lm'``, analytic Jacobian).
- :class:`NARXModel`, the time-series layer: lag embedding of ``(u, y)`` records, a model
  sample time that is a multiple of the data's, training on one-step, k-step or free-run
  (simulation) error, predictions, the controller's :meth:`NARXModel.predict_horizon` and
  safe save/load.

Presets: :func:`fit_paper_model` (the paper's 4-7-1, one-step LM at 0.2 s) and
:func:`fit_best_model` (:data:`BEST_PARAMS` on :data:`BEST_DATA`). What they give on the
2000-sample seed-1 test record is printed by ``python benchmarks/bench_narx.py``: the
paper's structure predicts one step well but drifts in free run, because the slow level
``h`` is only weakly visible in two consecutive outputs; the best recipe gives the
network 200 s of input history at a 5-s sample time, from which ``h`` follows.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import numbers
import warnings
import zipfile
from dataclasses import dataclass, field

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPRegressor
from sklearn.utils.validation import check_is_fitted, validate_data

from cstrctl import _narx_net as _net
from cstrctl._narx_lm import SOLVERS, levenberg_marquardt
from cstrctl._narx_rollout import block_lengths, block_matrix, input_features, rollout
from cstrctl._validate import as_float_array, check_finite_positive, check_int

__all__ = [
    "BEST_DATA",
    "BEST_PARAMS",
    "CONTROL_DATA",
    "CONTROL_PARAMS",
    "LOSSES",
    "PAPER_PARAMS",
    "NARXModel",
    "NARXRegressor",
    "SweepResult",
    "concatenate_records",
    "decimate_io",
    "fit_best_model",
    "fit_control_model",
    "fit_paper_model",
    "hidden_size_sweep",
    "lag_embed",
    "nrmse",
]

#: Training losses of :class:`NARXModel`.
LOSSES = ("one_step", "k_step", "free_run")

#: Version of the file format written by :meth:`NARXModel.save`.
FORMAT_VERSION = 1
_FORMAT_NAME = "cstrctl.narx.NARXModel"


# --------------------------------------------------------------------------- helpers
def _max_lag(n_output_lags, n_input_lags, input_delay, input_blocks=None):
    return max(n_output_lags, n_input_lags + input_delay + _block_span(input_blocks))


def _block_span(input_blocks):
    return sum(block_lengths(input_blocks))


def _check_blocks(input_blocks):
    """``None`` or groups ``((n_blocks, block_length), ...)`` of ints >= 1.

    Accepts one pair ``(n_blocks, block_length)`` or a sequence of pairs (most recent
    group first), as tuples or lists (a loaded model's JSON gives lists).
    """
    if input_blocks is None:
        return None
    bad = ValueError("`input_blocks` must be None, a pair (n_blocks, block_length) or a "
                     f"sequence of such pairs; got {input_blocks!r}.")
    if isinstance(input_blocks, str | bytes) or not hasattr(input_blocks, "__len__") \
            or len(input_blocks) == 0:
        raise bad
    groups = input_blocks
    if isinstance(groups[0], numbers.Integral):
        groups = (groups,)
    out = []
    for g in groups:
        if isinstance(g, str | bytes) or not hasattr(g, "__len__") or len(g) != 2:
            raise bad
        out.append((check_int("n_blocks", g[0], minimum=1),
                    check_int("block_length", g[1], minimum=1)))
    return tuple(out)


def _check_lags(n_output_lags, n_input_lags, input_delay):
    na = check_int("n_output_lags", n_output_lags, minimum=1)
    nb = check_int("n_input_lags", n_input_lags, minimum=1)
    nk = check_int("input_delay", input_delay, minimum=0)
    return na, nb, nk


def _check_record(u, y):
    u = as_float_array("u", u, shape=(None,), allow_column=True)
    y = as_float_array("y", y, shape=(None,), allow_column=True)
    if u.size != y.size:
        raise ValueError(f"`u` and `y` must have the same length; got {u.size} and {y.size}.")
    return u, y


def lag_embed(u, y, *, n_output_lags=2, n_input_lags=2, input_delay=0, input_blocks=None):
    """The NARX regressor matrix and targets of a record (a pure function).

    Parameters
    ----------
    u, y : array_like, shape (n_samples,) or (n_samples, 1)
        Input and output records, time first, same length.
    n_output_lags, n_input_lags, input_delay : int, default=2, 2, 0
        ``na``, ``nb``, ``nk`` of the lag convention in the module docstring.
    input_blocks : (int, int) or sequence of (int, int), optional
        ``(nB, L)``: append the means of ``u`` over ``nB`` consecutive blocks of ``L``
        samples before the dense input lags: column ``na + nb + j`` holds
        ``mean(u[t-nk-nb-(j+1)L : t-nk-nb-jL])`` (long input memory in few regressors).
        A sequence of such pairs lays the groups back to back, most recent first.

    Returns
    -------
    X : ndarray, shape (n_samples - max_lag, na + nb [+ nB])
        Row ``i`` (target index ``t = max_lag + i``) holds
        ``[y[t-1], ..., y[t-na], u[t-1-nk], ..., u[t-nk-nb]]`` (then the block means).
    target : ndarray, shape (n_samples - max_lag,)
        ``y[max_lag:]``.

    Raises
    ------
    ValueError
        If the lengths differ, a value is not finite, or the record is not longer than
        ``max_lag = max(na, nb + nk + nB L)``.

    Examples
    --------
    >>> X, t = lag_embed([0., 1., 2., 3.], [10., 11., 12., 13.])
    >>> X
    array([[11., 10.,  1.,  0.],
           [12., 11.,  2.,  1.]])
    >>> t
    array([12., 13.])
    """
    na, nb, nk = _check_lags(n_output_lags, n_input_lags, input_delay)
    blocks = _check_blocks(input_blocks)
    u, y = _check_record(u, y)
    m = _max_lag(na, nb, nk, blocks)
    if y.size <= m:
        raise ValueError(f"the record must be longer than max_lag = {m} samples for these "
                         f"lags; got n_samples = {y.size}.")
    n = y.size
    cols = [y[m - lag:n - lag] for lag in range(1, na + 1)]
    cols += [u[m - 1 - nk - i:n - 1 - nk - i] for i in range(nb)]
    X = np.column_stack(cols)
    if blocks:
        X = np.column_stack([X, input_features(u, 0, nk + nb, blocks)[m:]])
    return X, y[m:].copy()


def decimate_io(u, y, factor):
    """Resample a record to ``factor`` times its sample time.

    Outputs are sampled (``y_m[j] = y[j factor]``: ``y`` is a state sample); inputs are
    averaged over each block (``u_m[j] = mean(u[j factor:(j+1) factor])``), which is the
    held value when ``u`` is constant over the block (a controller holding its move, or
    steps aligned with the coarse grid) and the best constant approximation otherwise.
    A trailing incomplete block is dropped.

    Parameters
    ----------
    u, y : array_like, shape (n_samples,) or (n_samples, 1)
    factor : int
        Ratio of the new to the old sample time, ``>= 1``.

    Returns
    -------
    u_m, y_m : ndarray, shape (n_samples // factor,)

    Examples
    --------
    >>> decimate_io([1., 1., 2., 4.], [0., 1., 2., 3.], 2)
    (array([1., 3.]), array([0., 2.]))
    """
    factor = check_int("factor", factor, minimum=1)
    u, y = _check_record(u, y)
    n = y.size // factor
    return u[:n * factor].reshape(n, factor).mean(axis=1), y[:n * factor:factor].copy()


def nrmse(y, yhat, start=0):
    """Normalised RMSE ``sqrt(mean((y - yhat)**2)) / std(y)`` over ``[start:]``."""
    y = np.asarray(y, dtype=float).ravel()[start:]
    yhat = np.asarray(yhat, dtype=float).ravel()[start:]
    return float(np.sqrt(np.mean((y - yhat) ** 2)) / np.std(y))


def _standardise(a, axis=0):
    mean = a.mean(axis=axis)
    scale = a.std(axis=axis)
    scale = np.where(scale > 1e-12 * np.maximum(1.0, np.abs(mean)), scale, 1.0)
    return mean, scale


# ------------------------------------------------------------------ the regressor
class NARXRegressor(RegressorMixin, BaseEstimator):
    """One-hidden-layer network regressor: MLPRegressor first, then Levenberg-Marquardt.

    Works on a plain regressor matrix (see :func:`lag_embed`), so it follows the
    scikit-learn estimator contract; :class:`NARXModel` adds the time-series layer.

    Parameters
    ----------
    hidden_layer_size : int, default=7
        Number of hidden units (the paper: 7).
    activation : {'tanh', 'logistic'}, default='tanh'
        Hidden activation; the output unit is linear.
    alpha : float, default=1e-4
        L2 weight decay, with scikit-learn's meaning: the cost is
        ``0.5 * sum(e**2) + 0.5 * alpha * ||w||**2`` on standardised targets (biases are
        not penalised). In LM it enters as extra residuals ``sqrt(alpha) * w``.
    scale : bool, default=True
        Standardise inputs and target (mean 0, std 1) before training.
    init_max_iter : int, default=200
        Iterations of the initial ``MLPRegressor`` fit (L-BFGS). Its non-convergence
        warning is silenced: it is only a starting point.
    max_nfev : int, default=200
        Limit on residual evaluations of the LM refinement (``0`` skips LM).
    tol : float, default=1e-8
        ``ftol``, ``xtol`` and ``gtol`` of ``least_squares``.
    early_stopping : bool, default=False
        Hold out the last ``validation_fraction`` of the rows (as one block, in order)
        and return the LM iterate with the smallest validation MSE, stopping after
        ``n_iter_no_change`` iterations without improvement.
    validation_fraction : float, default=0.25
    n_iter_no_change : int, default=10
    solver : {'minpack', 'normal'}, default='minpack'
        ``'minpack'``: :func:`scipy.optimize.least_squares` with ``method='lm'``;
        ``'normal'``: the same Levenberg-Marquardt step on the normal equations
        (MATLAB's ``trainlm``), much faster for many parameters and samples.
    random_state : int, RandomState instance or None, default=None
        Seeds the initial weights (passed to ``MLPRegressor``).

    Attributes
    ----------
    coefs_, intercepts_ : list of ndarray
        Weights ``[W1 (n_features, n_hidden), W2 (n_hidden, 1)]`` and biases, acting on
        standardised data (as in ``MLPRegressor``).
    x_mean_, x_scale_ : ndarray, shape (n_features_in_,)
    y_mean_, y_scale_ : float
    n_features_in_ : int
    n_params_ : int
    init_n_iter_ : int
        Iterations of the initial MLP fit.
    optimize_result_ : scipy.optimize.OptimizeResult or None
        The LM result (``None`` when ``max_nfev=0``), with ``train_loss`` and
        ``validation_loss`` histories.

    Notes
    -----
    Levenberg-Marquardt on a network's residuals is the method of Hagan and Menhaj
    (1994), MATLAB's ``trainlm``. The Jacobian of the residuals with respect to the
    weights is computed analytically in one vectorised pass.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> X = rng.uniform(-1, 1, (300, 2))
    >>> y = np.tanh(X[:, 0]) - 0.5 * X[:, 1]
    >>> reg = NARXRegressor(hidden_layer_size=3, random_state=0).fit(X, y)
    >>> bool(reg.score(X, y) > 0.999)
    True
    """

    def __init__(self, hidden_layer_size=7, *, activation="tanh", alpha=1e-4, scale=True,
                 init_max_iter=200, max_nfev=200, tol=1e-8, early_stopping=False,
                 validation_fraction=0.25, n_iter_no_change=10, solver="minpack",
                 random_state=None):
        self.hidden_layer_size = hidden_layer_size
        self.activation = activation
        self.alpha = alpha
        self.scale = scale
        self.init_max_iter = init_max_iter
        self.max_nfev = max_nfev
        self.tol = tol
        self.early_stopping = early_stopping
        self.validation_fraction = validation_fraction
        self.n_iter_no_change = n_iter_no_change
        self.solver = solver
        self.random_state = random_state

    # ---- parameter checks (shared with NARXModel)
    def _check_params(self):
        check_int("hidden_layer_size", self.hidden_layer_size, minimum=1)
        if self.activation not in _net.ACTIVATIONS:
            raise ValueError(f"`activation` must be one of {_net.ACTIVATIONS}; "
                             f"got {self.activation!r}.")
        for name in ("alpha", "tol"):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, numbers.Real)
                    or not np.isfinite(value) or value < 0):
                raise ValueError(f"`{name}` must be a finite number >= 0; got {value!r}.")
        check_int("init_max_iter", self.init_max_iter, minimum=1)
        check_int("max_nfev", self.max_nfev, minimum=0)
        check_int("n_iter_no_change", self.n_iter_no_change, minimum=1)
        if self.solver not in SOLVERS:
            raise ValueError(f"`solver` must be one of {SOLVERS}; got {self.solver!r}.")
        vf = self.validation_fraction
        if isinstance(vf, bool) or not isinstance(vf, numbers.Real) or not 0 < vf < 1:
            raise ValueError(f"`validation_fraction` must be a number in (0, 1); got {vf!r}.")

    def fit(self, X, y):
        """Fit the network to ``X`` (n_samples, n_features) and ``y`` (n_samples,).

        Returns
        -------
        self

        Raises
        ------
        ValueError
            On NaN/inf, mismatched lengths, bad parameters, or fewer residuals than
            network parameters (checked before any work).
        """
        self._check_params()
        X, y = validate_data(self, X, y, y_numeric=True)
        X = X.astype(float, copy=False)
        y = y.astype(float, copy=False)
        n_in, n_h = X.shape[1], self.hidden_layer_size
        n_val = round(self.validation_fraction * y.size) if self.early_stopping else 0
        if self.early_stopping and (n_val < 1 or y.size - n_val < 1):
            raise ValueError("`early_stopping` needs at least one training and one "
                             f"validation row; got n_samples = {y.size}.")
        n_tr = y.size - n_val
        p = _net.n_params(n_in, n_h)
        n_decay = n_h * (n_in + 1) if self.alpha > 0 else 0
        if self.max_nfev and n_tr + n_decay < p:
            raise ValueError(
                f"too few samples: n_samples = {n_tr} (+{n_decay} weight-decay terms) for "
                f"{p} network parameters; Levenberg-Marquardt needs at least as many "
                "residuals as parameters.")
        if self.scale:
            x_mean, x_scale = _standardise(X[:n_tr])
            y_mean, y_scale = (float(v) for v in _standardise(y[:n_tr]))
        else:
            x_mean, x_scale = np.zeros(n_in), np.ones(n_in)
            y_mean, y_scale = 0.0, 1.0
        Xs = (X - x_mean) / x_scale
        ys = (y - y_mean) / y_scale
        mlp = MLPRegressor(hidden_layer_sizes=(n_h,), activation=self.activation,
                           solver="lbfgs", alpha=self.alpha, max_iter=self.init_max_iter,
                           random_state=self.random_state)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            mlp.fit(Xs[:n_tr], ys[:n_tr])
        theta = _net.pack(mlp.coefs_[0], mlp.intercepts_[0], mlp.coefs_[1][:, 0],
                          mlp.intercepts_[1][0])
        result = None
        if self.max_nfev:
            Xt, yt = Xs[:n_tr], ys[:n_tr]

            def residuals(th):
                return _net.forward_scaled(th, Xt, n_h, self.activation)[0] - yt

            def jacobian(th):
                return _net.jacobian_scaled(th, Xt, n_h, self.activation)

            validation = None
            if n_val:
                Xv, yv = Xs[n_tr:], ys[n_tr:]

                def validation(th):
                    e = _net.forward_scaled(th, Xv, n_h, self.activation)[0] - yv
                    return float(np.mean(e * e))

            result = levenberg_marquardt(
                residuals, jacobian, theta, n_data_residuals=n_tr, alpha=self.alpha,
                weight_mask=_net.weight_mask(n_in, n_h), max_nfev=self.max_nfev,
                tol=self.tol, validation=validation, n_iter_no_change=self.n_iter_no_change,
                solver=self.solver)
            theta = result.x
            if not result.success:
                warnings.warn(f"Levenberg-Marquardt did not converge: {result.message}",
                              ConvergenceWarning, stacklevel=2)
        self._set_weights(theta, n_in)
        self.x_mean_, self.x_scale_ = x_mean, x_scale
        self.y_mean_, self.y_scale_ = y_mean, y_scale
        self.n_params_ = p
        self.init_n_iter_ = int(mlp.n_iter_)
        self.optimize_result_ = result
        return self

    def _set_weights(self, theta, n_in):
        W1, b1, W2, b2 = _net.unpack(np.asarray(theta, dtype=float), n_in,
                                     self.hidden_layer_size)
        self.coefs_ = [W1.copy(), W2.copy()[:, None]]
        self.intercepts_ = [b1.copy(), np.array([b2])]

    def _theta(self):
        return _net.pack(self.coefs_[0], self.intercepts_[0], self.coefs_[1][:, 0],
                         self.intercepts_[1][0])

    def _net(self):
        return _net.Net(self._theta(), self.hidden_layer_size, self.activation,
                        self.x_mean_, self.x_scale_, self.y_mean_, self.y_scale_)

    def predict(self, X):
        """Network output for ``X`` of shape (n_samples, n_features_in_)."""
        check_is_fitted(self, "coefs_")
        X = validate_data(self, X, reset=False).astype(float, copy=False)
        return self._net().predict(X)

    def jacobian(self, X):
        """Analytic derivatives of the output at ``X``.

        Returns
        -------
        d_inputs : ndarray, shape (n_samples, n_features_in_)
            ``d yhat / d X``.
        d_params : ndarray, shape (n_samples, n_params_)
            ``d yhat / d theta`` with ``theta = [W1.ravel(), b1, W2, b2]``
            (standardised-space weights, as in ``coefs_``/``intercepts_``).
        """
        check_is_fitted(self, "coefs_")
        X = validate_data(self, X, reset=False).astype(float, copy=False)
        _, dfdx, dfdt = self._net().predict_with_derivatives(X)
        return dfdx, dfdt


# ------------------------------------------------------------------ the NARX model
class NARXModel(BaseEstimator):
    """Neural NARX model of a SISO record, with one-step, k-step and free-run training.

    Parameters
    ----------
    n_output_lags, n_input_lags, input_delay : int, default=2, 2, 0
        ``na``, ``nb``, ``nk`` (see the module docstring); ``max_lag_ = max(na, nb+nk)``.
    hidden_layer_size, activation, alpha, init_max_iter, tol, random_state
        Passed to :class:`NARXRegressor`.
    loss : {'one_step', 'k_step', 'free_run'}, default='one_step'
        Training loss after the initial fit. ``'one_step'``: plain LM on the regressor
        matrix. ``'k_step'``: LM on the stacked ``horizon``-step-ahead residuals of
        windows starting every ``window_stride`` samples (all ``1..horizon``-step errors
        of each window). ``'free_run'``: the same on non-overlapping windows of
        ``horizon`` samples, each simulated from measured initial outputs (simulation
        error over segments, multiple shooting without continuity constraints). The
        multi-step Jacobian is propagated through the recursion (forward sensitivities).
        Multi-step training starts from the one-step fit.
    horizon : int, default=7
        Window length of the multi-step losses (``N2 = 7`` of the controller).
    window_stride : int, default=1
        Spacing of window starts for ``'k_step'``.
    sample_time_multiple : int, default=1
        The model's sample time is ``dt_ = sample_time_multiple * data dt``; records
        are resampled by :func:`decimate_io` (outputs sampled, inputs block-averaged).
        Records passed to the prediction methods must be at ``dt_``.
    max_nfev : int, default=200
        LM residual evaluations of the one-step refinement.
    multistep_max_nfev : int, default=100
        LM residual evaluations of the multi-step stage.
    early_stopping : bool, default=False
        Keep the last ``validation_fraction`` of the (resampled) record as a validation
        block: each LM stage returns the iterate with the smallest validation loss (of
        that stage's kind) and stops after ``n_iter_no_change`` iterations without
        improvement.
    validation_fraction : float, default=0.25
    n_iter_no_change : int, default=10
    validation_metric : {'loss', 'free_run'}, default='loss'
        What early stopping watches: the training loss's kind on the validation block,
        or the free-run (simulation) error of the validation block (each continuous part
        simulated from its measured initial outputs). With ``'free_run'`` and
        ``loss='one_step'`` the one-step LM runs at this layer so it can be watched.
    difference_inputs : bool, default=False
        Feed the network ``y(t), y(t) - y(t-1), ..., y(t-na+2) - y(t-na+1)`` instead of
        the raw output lags (a fixed linear change of coordinates: the same model class,
        better-conditioned standardised inputs).
    predict_increment : bool, default=False
        The network predicts ``y(t+1) - y(t)`` (a linear skip term ``y(t)`` is added).
    solver : {'minpack', 'normal'}, default='minpack'
        LM implementation of every stage, see :class:`NARXRegressor`.
    input_blocks : (int, int) or sequence of (int, int), optional
        ``(n_blocks, block_length)``: long input memory at the model's own sample time.
        The network also gets the means of ``u`` over ``n_blocks`` consecutive blocks
        of ``block_length`` samples before the dense input lags (see :func:`lag_embed`),
        e.g. ``(40, 25)`` at 0.2 s gives 200 s of input history in 40 regressors. Groups
        ``((n1, L1), (n2, L2), ...)`` (most recent first) give blocks that lengthen into
        the past, e.g. ``((5, 10), (5, 40), (5, 120))``: 170 s in 15 regressors. The
        slow level ``h`` is a function of the input history alone, so this gives it to
        the network without 1000 lags.

    Attributes
    ----------
    regressor_ : NARXRegressor
        The fitted network (with the final weights).
    dt_ : float
        Model sample time (s).
    data_dt_ : float
        Sample time of the training data (s).
    max_lag_ : int
        Initial samples a prediction needs.
    n_input_history_ : int
        Past inputs :meth:`predict_horizon` reads (``u_past`` must be at least this
        long): ``n_input_lags + input_delay + n_blocks * block_length``.
    optimize_result_ : OptimizeResult
        Result of the last LM stage (multi-step if ``loss != 'one_step'``).
    n_train_samples_ : int
        Samples (at ``dt_``) used for training, validation block excluded.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> u = np.repeat(rng.uniform(-1, 1, 60), 10)
    >>> y = np.zeros(u.size)
    >>> for t in range(1, u.size):
    ...     y[t] = 0.8 * y[t - 1] + 0.3 * np.tanh(u[t - 1])
    >>> model = NARXModel(n_output_lags=1, n_input_lags=1, hidden_layer_size=2,
    ...                   random_state=0).fit(u, y, dt=1.0)
    >>> bool(nrmse(y, model.simulate(u, y[:1])) < 0.01)
    True
    """

    def __init__(self, n_output_lags=2, n_input_lags=2, input_delay=0, *,
                 hidden_layer_size=7, activation="tanh", alpha=1e-4, loss="one_step",
                 horizon=7, window_stride=1, sample_time_multiple=1, init_max_iter=200,
                 max_nfev=200, multistep_max_nfev=100, tol=1e-8, early_stopping=False,
                 validation_fraction=0.25, n_iter_no_change=10, validation_metric="loss",
                 difference_inputs=False, predict_increment=False, solver="minpack",
                 input_blocks=None, random_state=None):
        self.n_output_lags = n_output_lags
        self.n_input_lags = n_input_lags
        self.input_delay = input_delay
        self.hidden_layer_size = hidden_layer_size
        self.activation = activation
        self.alpha = alpha
        self.loss = loss
        self.horizon = horizon
        self.window_stride = window_stride
        self.sample_time_multiple = sample_time_multiple
        self.init_max_iter = init_max_iter
        self.max_nfev = max_nfev
        self.multistep_max_nfev = multistep_max_nfev
        self.tol = tol
        self.early_stopping = early_stopping
        self.validation_fraction = validation_fraction
        self.n_iter_no_change = n_iter_no_change
        self.validation_metric = validation_metric
        self.difference_inputs = difference_inputs
        self.predict_increment = predict_increment
        self.solver = solver
        self.input_blocks = input_blocks
        self.random_state = random_state

    # ---------------------------------------------------------------- fitting
    def _blocks(self):
        return _check_blocks(self.input_blocks)

    def _n_inputs(self):
        """Network inputs: output lags, dense input lags, block means."""
        return self.n_output_lags + self.n_input_lags + len(block_lengths(self._blocks()))

    @property
    def n_network_inputs(self):
        """Inputs of the network: output lags, input lags and input block means."""
        return self._n_inputs()

    def _structure(self):
        """The fixed linear maps ``(transform, skip)`` of the regressor (or None)."""
        na = self.n_output_lags
        n_in = self._n_inputs()
        transform = skip = None
        if self.difference_inputs and na > 1:
            transform = np.eye(n_in)
            for i in range(1, na):
                transform[i - 1, i] = 1.0
                transform[i, i] = -1.0
        if self.predict_increment:
            skip = np.zeros(n_in)
            skip[0] = 1.0
        return transform, skip

    def _make_regressor(self, *, early_stopping):
        return NARXRegressor(
            self.hidden_layer_size, activation=self.activation, alpha=self.alpha,
            init_max_iter=self.init_max_iter, max_nfev=self.max_nfev, tol=self.tol,
            early_stopping=early_stopping, validation_fraction=self.validation_fraction,
            n_iter_no_change=self.n_iter_no_change, solver=self.solver,
            random_state=self.random_state)

    def _check_params(self):
        na, nb, nk = _check_lags(self.n_output_lags, self.n_input_lags, self.input_delay)
        if self.loss not in LOSSES:
            raise ValueError(f"`loss` must be one of {LOSSES}; got {self.loss!r}.")
        check_int("horizon", self.horizon, minimum=1)
        check_int("window_stride", self.window_stride, minimum=1)
        check_int("sample_time_multiple", self.sample_time_multiple, minimum=1)
        check_int("multistep_max_nfev", self.multistep_max_nfev, minimum=0)
        if self.validation_metric not in ("loss", "free_run"):
            raise ValueError("`validation_metric` must be 'loss' or 'free_run'; "
                             f"got {self.validation_metric!r}.")
        for name in ("difference_inputs", "predict_increment"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise TypeError(f"`{name}` must be a bool; got {getattr(self, name)!r}.")
        self._blocks()
        self._make_regressor(early_stopping=self.early_stopping)._check_params()
        return na, nb, nk

    def fit(self, data, y=None, *, dt=None):
        """Fit the model to a record.

        Parameters
        ----------
        data : IODataset or array_like
            An :class:`cstrctl.data.IODataset` (any object with ``u``, ``y`` and ``dt``),
            or the input record ``u`` (n_samples,) / (n_samples, 1) with ``y`` given.
        y : array_like, optional
            The output record when ``data`` is an input array.
        dt : float, optional
            Sample time of arrays (s); required with arrays, not allowed with a dataset.

        Returns
        -------
        self

        Raises
        ------
        ValueError
            Bad parameters, NaN/inf, mismatched lengths, or too few samples for the lags
            and the network (all checked before training).
        """
        na, nb, nk = self._check_params()
        u, y, data_dt, seg_starts = _unpack_data(data, y, dt)
        m = self.sample_time_multiple
        u, y, seg = _decimate_segments(u, y, seg_starts, m)
        blocks = self._blocks()
        max_lag = _max_lag(na, nb, nk, blocks)
        n_val = round(self.validation_fraction * y.size) if self.early_stopping else 0
        n_tr = y.size - n_val
        multi = self.loss != "one_step"
        # one-step LM at the model level, to early-stop it on the free-run error
        model_level = multi or (self.early_stopping and self.validation_metric == "free_run")
        h = self.horizon if multi else 1
        need = max_lag + h
        if n_tr < need or (n_val and n_val < need):
            raise ValueError(
                f"too few samples for max_lag = {max_lag} and horizon {h}: need at least "
                f"{need} samples at the model sample time in the training"
                + (" and in the validation block" if n_val else "")
                + f"; got n_samples = {y.size} after resampling by {m}.")
        X, target = lag_embed(u, y, n_output_lags=na, n_input_lags=nb, input_delay=nk,
                              input_blocks=blocks)
        # rows whose lag window straddles a restart of the plant are dropped
        rows_t = np.arange(max_lag, y.size)
        keep = rows_t - seg[0][rows_t] >= max_lag
        X, target, rows_t = X[keep], target[keep], rows_t[keep]
        transform, skip = self._structure()
        if skip is not None:
            target = target - X @ skip
        if transform is not None:
            X = X @ transform
        n_tr_rows = int(np.sum(rows_t < n_tr))
        reg = self._make_regressor(early_stopping=False)
        if model_level and not multi:
            reg.set_params(max_nfev=0)  # MLP init only; LM below
        elif n_val and not multi:
            # the regressor's validation block is its last rows: the record's last n_val
            reg.set_params(early_stopping=True,
                           validation_fraction=(target.size - n_tr_rows) / target.size)
        if model_level and n_val:
            X_fit, t_fit = X[:n_tr_rows], target[:n_tr_rows]
        else:
            X_fit, t_fit = X, target
        reg.fit(X_fit, t_fit)
        result = reg.optimize_result_
        self.regressor_ = reg
        if multi and self.multistep_max_nfev:
            result = self._fit_multistep(u, y, n_tr, max_lag, seg, h, self.multistep_max_nfev)
        elif model_level and self.max_nfev:
            result = self._fit_multistep(u, y, n_tr, max_lag, seg, 1, self.max_nfev)
        self.dt_ = float(data_dt * m)
        self.data_dt_ = float(data_dt)
        self.max_lag_ = max_lag
        self.n_input_history_ = nb + nk + _block_span(blocks)
        self.optimize_result_ = result
        self.n_train_samples_ = int(n_tr)
        return self

    def _windows(self, n_first, n_stop, max_lag, seg, h):
        """Window starts within samples [n_first, n_stop) for the multi-step loss.

        A window lies inside one continuous segment and starts ``max_lag`` samples after
        the segment's start.
        """
        lo = max(n_first, max_lag)
        step = {"free_run": h, "k_step": self.window_stride}.get(self.loss, 1)
        seg_start, seg_stop = seg
        starts = []
        for a in np.unique(seg_start[lo:n_stop]):
            first = max(lo, a + max_lag)
            stop = min(n_stop, int(seg_stop[a]))
            starts.append(np.arange(first, stop - h + 1, step))
        return np.concatenate(starts) if starts else np.zeros(0, dtype=int)

    def _fit_multistep(self, u, y, n_tr, max_lag, seg, h, max_nfev):
        na = self.n_output_lags
        net0 = self._fitted_net()
        U = input_features(u, self.n_input_lags, self.input_delay, self._blocks())
        starts = self._windows(0, n_tr, max_lag, seg, h)
        if starts.size == 0:
            raise ValueError(f"too few samples: no window of horizon {h} fits in a "
                             "continuous training segment.")
        n_res = starts.size * h
        # residuals normalised so that their squared sum weighs like a one-step sum over
        # the training record: alpha keeps its meaning across losses
        w = np.sqrt((n_tr - max_lag) / n_res) / net0.y_scale
        target = y[starts[:, None] + np.arange(h)]

        def residuals(th):
            pred, _ = rollout(net0.with_theta(th), y, U, starts, h, na)
            return ((pred - target) * w).ravel()

        def jacobian(th):
            _, S = rollout(net0.with_theta(th), y, U, starts, h, na, sensitivities=True)
            return S.reshape(n_res, -1) * w

        validation = None
        vstarts = self._windows(n_tr, y.size, max_lag, seg, h) if n_tr < y.size else ()
        if n_tr < y.size and self.validation_metric == "free_run":
            validation = self._free_run_validation(net0, u, y, U, n_tr, max_lag, seg)
        elif len(vstarts):
            vtarget = y[vstarts[:, None] + np.arange(h)]

            def validation(th):
                pred, _ = rollout(net0.with_theta(th), y, U, vstarts, h, na)
                e = (pred - vtarget) / net0.y_scale
                return float(np.mean(e * e))

        n_in = net0.n_inputs
        result = levenberg_marquardt(
            residuals, jacobian, net0.theta, n_data_residuals=n_res, alpha=self.alpha,
            weight_mask=_net.weight_mask(n_in, self.hidden_layer_size),
            max_nfev=max_nfev, tol=self.tol, validation=validation,
            n_iter_no_change=self.n_iter_no_change, what="the multi-step windows",
            solver=self.solver)
        self.regressor_._set_weights(result.x, n_in)
        return result

    def _free_run_validation(self, net0, u, y, U, n_tr, max_lag, seg):
        """MSE (standardised) of free runs over each continuous part of the validation."""
        parts = []
        for a in np.unique(seg[0][n_tr:]):
            first = max(n_tr, int(a) + max_lag)
            stop = int(seg[1][a])
            if stop > first:
                parts.append((first, stop))

        def validation(th):
            net = net0.with_theta(th)
            sq, count = 0.0, 0
            for first, stop in parts:
                pred, _ = rollout(net, y, U, np.array([first]), stop - first,
                                  self.n_output_lags)
                e = (pred[0] - y[first:stop]) / net0.y_scale
                sq += float(e @ e)
                count += e.size
            return sq / max(count, 1)

        return validation

    # ------------------------------------------------------------- prediction
    def _fitted_net(self):
        check_is_fitted(self, "regressor_")
        transform, skip = self._structure()
        return dataclasses.replace(self.regressor_._net(), transform=transform, skip=skip)

    def _record(self, u, y):
        u, y = _check_record(u, y)
        if y.size <= self.max_lag_:
            raise ValueError(f"the record must be longer than max_lag_ = {self.max_lag_} "
                             f"samples; got n_samples = {y.size}.")
        return u, y

    def predict_one_step(self, u, y):
        """One-step-ahead predictions: ``yhat[t]`` from measured ``y[:t]``, ``u[:t]``.

        Parameters
        ----------
        u, y : array_like, shape (n_samples,) or (n_samples, 1)
            Record at the model's sample time ``dt_``.

        Returns
        -------
        ndarray, shape (n_samples,)
            The first ``max_lag_`` entries are copied from ``y``.
        """
        return self.predict_k_step(u, y, 1)

    def predict_k_step(self, u, y, k):
        """k-step-ahead predictions: ``yhat[t]`` from outputs up to ``y[t-k]``.

        The model is fed its own predictions for ``y[t-k+1], ..., y[t-1]`` and the
        measured inputs up to ``u[t-1]``.

        Parameters
        ----------
        u, y : array_like, shape (n_samples,) or (n_samples, 1)
            Record at the model's sample time ``dt_``.
        k : int
            Prediction horizon (samples), ``>= 1``; ``k = 1`` is one-step-ahead.

        Returns
        -------
        ndarray, shape (n_samples,)
            The first ``max_lag_ + k - 1`` entries are copied from ``y``.
        """
        net = self._fitted_net()
        k = check_int("k", k, minimum=1)
        u, y = self._record(u, y)
        m = self.max_lag_
        yhat = y.copy()
        if y.size - m < k:
            return yhat
        U = input_features(u, self.n_input_lags, self.input_delay, self._blocks())
        starts = np.arange(m, y.size - k + 1)
        pred, _ = rollout(net, y, U, starts, k, self.n_output_lags)
        yhat[m + k - 1:] = pred[:, -1]
        return yhat

    def simulate(self, u, y_init):
        """Free-run simulation: the model fed its own outputs.

        Parameters
        ----------
        u : array_like, shape (n_samples,) or (n_samples, 1)
            Input record at ``dt_``.
        y_init : array_like, shape (max_lag_,)
            Initial outputs ``y[0], ..., y[max_lag_ - 1]``.

        Returns
        -------
        ndarray, shape (n_samples,)
            ``yhat[:max_lag_] = y_init``, then the model's own outputs.
        """
        net = self._fitted_net()
        u = as_float_array("u", u, shape=(None,), allow_column=True)
        y_init = as_float_array("y_init", np.ravel(y_init), shape=(self.max_lag_,))
        A, a, v, c, lin = net.unscaled_weights()
        act = net.activation
        na, nb, nk = self.n_output_lags, self.n_input_lags, self.input_delay
        n = u.size
        yhat = np.empty(max(n, self.max_lag_))
        yhat[:self.max_lag_] = y_init
        Ay, Au, ly = A[:na], A[na:], lin[:na]
        # the input part of the hidden pre-activation for every target t, in one product
        U = input_features(u, nb, nk, self._blocks())
        zu = np.full((n, a.size), np.nan)
        cu = np.full(n, np.nan)
        if n > self.max_lag_:
            zu[self.max_lag_:] = U[self.max_lag_:] @ Au + a
            cu[self.max_lag_:] = U[self.max_lag_:] @ lin[na:] + c
        for t in range(self.max_lag_, n):
            ylags = yhat[t - na:t][::-1]
            z = ylags @ Ay + zu[t]
            hid = np.tanh(z) if act == "tanh" else 0.5 * (1.0 + np.tanh(0.5 * z))
            yhat[t] = cu[t] + ylags @ ly + hid @ v
        return yhat[:n]

    def predict_horizon(self, y_past, u_past, u_future):
        """Recursive predictions over a horizon and their derivatives w.r.t. the inputs.

        Parameters
        ----------
        y_past : array_like, shape (>= n_output_lags,)
            Measured outputs, most recent last (``y_past[-1] = y(k)``).
        u_past : array_like, shape (>= n_input_history_,)
            Past inputs, most recent last (``u_past[-1] = u(k-1)``);
            ``n_input_history_ = n_input_lags + input_delay`` without ``input_blocks``.
        u_future : array_like, shape (N,)
            Planned inputs ``u(k), ..., u(k+N-1)``.

        Returns
        -------
        yhat : ndarray, shape (N,)
            Predictions ``y(k+1), ..., y(k+N)``.
        dyhat_du : ndarray, shape (N, N)
            ``d yhat[i] / d u_future[j]``, analytic (forward recursion through the
            predictions); zero for ``j > i - input_delay``. With ``input_blocks`` the
            future inputs also enter the block means as the window slides: the block
            means are a fixed linear map of the raw input lags, folded into the
            network's input weights, so the same recursion gives their derivatives.
        """
        cache = self.__dict__.get("_horizon_cache")
        if cache is None or cache[0] is not self.regressor_:
            cache = self._build_horizon_cache()
        _, na, nb, nk, Ay, Au, a, v, c, ly, lu, logistic = cache
        y_past = np.asarray(y_past, dtype=float).ravel()
        u_past = np.asarray(u_past, dtype=float).ravel()
        u_future = np.asarray(u_future, dtype=float).ravel()
        if y_past.size < na:
            raise ValueError(f"`y_past` must have at least n_output_lags = {na} entries; "
                             f"got {y_past.size}.")
        p = nb + nk  # nb: raw input lags (dense lags and the blocks' samples)
        if u_past.size < p:
            raise ValueError(f"`u_past` must have at least n_input_history_ = "
                             f"{p} entries; got {u_past.size}.")
        N = u_future.size
        if N < 1:
            raise ValueError("`u_future` must have at least one entry; got 0.")
        uall = np.concatenate([u_past[-p:], u_future])  # u(k+j) = uall[p + j]
        # input lags of every step at once: row i holds u(k+i-nk-l), l = 0..nb-1
        idx = (p - nk) + np.arange(N)[:, None] - np.arange(nb)
        Ui = uall[idx]
        Zu = Ui @ Au + a
        Cu = Ui @ lu + c
        ybuf = np.empty(na + N)  # y(k+1+i) = ybuf[na + i]
        ybuf[:na] = y_past[-na:]
        H = np.empty((N, a.size))
        for i in range(N):
            ylags = ybuf[i:na + i][::-1]
            z = ylags @ Ay + Zu[i]
            hid = 0.5 * (1.0 + np.tanh(0.5 * z)) if logistic else np.tanh(z)
            H[i] = hid
            ybuf[na + i] = Cu[i] + ylags @ ly + hid @ v
        dH = H * (1.0 - H) if logistic else 1.0 - H * H
        Vd = dH * v
        Gy = Vd @ Ay.T + ly  # (N, na): d f_i / d y-lags
        # only lags l <= i - nk < N - nk can hold a planned input; the others (most of a
        # long block memory) read past inputs only and do not enter the Jacobian
        K = max(0, min(nb, N - nk))
        Gu = Vd @ Au[:K].T + lu[:K]  # (N, K): d f_i / d u-lags
        D = np.zeros((na + N, N))  # d ybuf / d u_future
        rows = idx[:, :K] - p  # index of u_future in each input lag (negative: past input)
        valid = rows >= 0
        for i in range(N):
            d = Gy[i] @ D[i:na + i][::-1]
            r = rows[i][valid[i]]
            d[r] += Gu[i][valid[i]]
            D[na + i] = d
        return ybuf[na:].copy(), D[na:].copy()

    def _build_horizon_cache(self):
        """Unscaled weights split by lag kind, kept for :meth:`predict_horizon`."""
        net = self._fitted_net()
        na, nb, nk = self.n_output_lags, self.n_input_lags, self.input_delay
        A, a, v, c, lin = net.unscaled_weights()
        # weights on the raw input lags u(t-1-nk-l): block means folded in
        T = block_matrix(nb, self._blocks())
        cache = (self.regressor_, na, T.shape[0], nk, A[:na].copy(), T @ A[na:], a, v, c,
                 lin[:na].copy(), T @ lin[na:], net.activation == "logistic")
        self.__dict__["_horizon_cache"] = cache
        return cache

    # ---------------------------------------------------------------- scores
    def score_record(self, u, y, *, k=7):
        """NRMSE of one-step, ``k``-step and free-run predictions, and of persistence.

        Each error is computed over the samples the prediction does not copy from ``y``
        (``start = max_lag_ + k - 1``; free run: ``max_lag_``), normalised by the std of
        ``y`` over the same samples. Persistence predicts ``yhat[t] = y[t-k]``.

        Returns
        -------
        dict
            Keys ``one_step``, ``k_step``, ``free_run``, ``persistence_one_step``,
            ``persistence_k_step``, ``k``.
        """
        u, y = self._record(u, y)
        m = self.max_lag_
        s1, sk = m, m + k - 1
        pers1 = np.concatenate([y[:1], y[:-1]])
        persk = np.concatenate([y[:k], y[:-k]])
        return {
            "one_step": nrmse(y, self.predict_one_step(u, y), s1),
            "k_step": nrmse(y, self.predict_k_step(u, y, k), sk),
            "free_run": nrmse(y, self.simulate(u, y[:m]), m),
            "persistence_one_step": nrmse(y, pers1, s1),
            "persistence_k_step": nrmse(y, persk, sk),
            "k": int(k),
        }

    # -------------------------------------------------------------- save/load
    def save(self, path):
        """Write the fitted model to ``path`` (npz with arrays + JSON metadata, no pickle)."""
        net = self._fitted_net()
        meta = {
            "format": _FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "params": {k: v for k, v in self.get_params().items()
                       if k != "random_state" or v is None or isinstance(v, int)},
            "dt_": self.dt_,
            "data_dt_": self.data_dt_,
            "max_lag_": self.max_lag_,
            "n_train_samples_": self.n_train_samples_,
            "y_mean_": net.y_mean,
            "y_scale_": net.y_scale,
        }
        with open(path, "wb") as fh:
            np.savez(fh, metadata=np.array(json.dumps(meta)), theta=net.theta,
                     x_mean=net.x_mean, x_scale=net.x_scale)

    @classmethod
    def load(cls, path):
        """Read a model written by :meth:`save`.

        Raises
        ------
        ValueError
            If the file is not a cstrctl NARX model file, is corrupt, or has an
            unsupported format version.
        """
        bad = f"`path` is not a cstrctl NARX model file: {path}"
        try:
            with np.load(path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise ValueError(f"{bad} ({exc}).") from exc
        if not isinstance(arrays, dict) or "metadata" not in arrays:
            raise ValueError(f"{bad} (no metadata).")
        try:
            meta = json.loads(str(arrays["metadata"]))
            fmt, version = meta["format"], meta["format_version"]
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{bad} (unreadable metadata).") from exc
        if fmt != _FORMAT_NAME:
            raise ValueError(f"{bad} (format {fmt!r}).")
        if version != FORMAT_VERSION:
            raise ValueError(f"unsupported NARX model format version {version!r} in {path}; "
                             f"this cstrctl reads version {FORMAT_VERSION}.")
        try:
            model = cls(**meta["params"])
            if model.input_blocks is not None:
                model.input_blocks = model._blocks()
            _, nb, nk = model._check_params()
            n_in, n_h = model._n_inputs(), model.hidden_layer_size
            theta = np.asarray(arrays["theta"], dtype=float)
            x_mean = np.asarray(arrays["x_mean"], dtype=float)
            x_scale = np.asarray(arrays["x_scale"], dtype=float)
            if theta.shape != (_net.n_params(n_in, n_h),) or x_mean.shape != (n_in,) \
                    or x_scale.shape != (n_in,):
                raise ValueError("array shapes do not match the parameters")
            if not (np.isfinite(theta).all() and np.isfinite(x_mean).all()
                    and np.isfinite(x_scale).all() and (x_scale > 0).all()):
                raise ValueError("`theta`, `x_mean` and `x_scale` must be finite and "
                                 "`x_scale` > 0")
            y_mean = float(meta["y_mean_"])
            if not np.isfinite(y_mean):
                raise ValueError(f"`y_mean_` must be finite; got {y_mean}")
            y_scale = check_finite_positive("y_scale_", meta["y_scale_"])
            dt = check_finite_positive("dt_", meta["dt_"])
            data_dt = check_finite_positive("data_dt_", meta["data_dt_"])
            if not np.isclose(dt, data_dt * model.sample_time_multiple, rtol=1e-9, atol=0):
                raise ValueError(f"`dt_` must be sample_time_multiple * data_dt_ = "
                                 f"{data_dt * model.sample_time_multiple}; got {dt}")
            max_lag = _max_lag(model.n_output_lags, nb, nk, model._blocks())
            if meta["max_lag_"] != max_lag:
                raise ValueError(f"`max_lag_` must be {max_lag} for these lags; got "
                                 f"{meta['max_lag_']!r}")
            reg = model._make_regressor(early_stopping=False)
            reg._set_weights(theta, n_in)
            reg.x_mean_, reg.x_scale_ = x_mean, x_scale
            reg.y_mean_, reg.y_scale_ = y_mean, y_scale
            reg.n_features_in_ = n_in
            reg.n_params_ = theta.size
            reg.init_n_iter_ = 0
            reg.optimize_result_ = None
            model.regressor_ = reg
            model.dt_ = dt
            model.data_dt_ = data_dt
            model.max_lag_ = max_lag
            model.n_input_history_ = nb + nk + _block_span(model._blocks())
            model.n_train_samples_ = int(meta["n_train_samples_"])
            model.optimize_result_ = None
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{bad} (corrupt content: {exc}).") from exc
        return model


def _unpack_data(data, y, dt):
    """``(u, y, dt)`` from an IODataset-like object or arrays."""
    if hasattr(data, "u") and hasattr(data, "y") and hasattr(data, "dt"):
        if y is not None or dt is not None:
            raise TypeError("pass either a dataset or arrays `u`, `y` with `dt`, not both.")
        u, yy = _check_record(data.u, data.y)
        starts = tuple(int(v) for v in getattr(data, "segment_starts", (0,)))
        return u, yy, check_finite_positive("dt", data.dt), starts
    if y is None:
        raise TypeError("`y` is required when `data` is an input array.")
    if dt is None:
        raise TypeError("`dt` (the sample time of the arrays, s) is required when fitting "
                        "on arrays.")
    u, y = _check_record(data, y)
    return u, y, check_finite_positive("dt", dt), (0,)


def _decimate_segments(u, y, starts, factor):
    """Resample each continuous segment; per sample, the start and stop of its segment."""
    bounds = [*starts, u.size]
    pieces = [decimate_io(u[a:b], y[a:b], factor) for a, b in itertools.pairwise(bounds)]
    pieces = [p for p in pieces if p[1].size] or [decimate_io(u, y, factor)]
    lengths = np.array([p[1].size for p in pieces])
    stops = np.cumsum(lengths)
    seg_start = np.repeat(stops - lengths, lengths)
    seg_stop = np.repeat(stops, lengths)
    u = np.concatenate([p[0] for p in pieces])
    y = np.concatenate([p[1] for p in pieces])
    return u, y, (seg_start, seg_stop)


# ------------------------------------------------------------------ presets
#: The paper's structure and training: 4-7-1, tanh, one-step LM (MATLAB's trainlm, 200
#: epochs) at the data's sample time.
PAPER_PARAMS = {"n_output_lags": 2, "n_input_lags": 2, "input_delay": 0,
                "hidden_layer_size": 7, "activation": "tanh", "loss": "one_step",
                "max_nfev": 200}

#: The best recipe found: a 5-s model (25 x 0.2 s) with 200 s of input memory
#: (40 input lags, 2 output lags), 42-7-1 tanh, one-step LM on the normal equations.
#: Why: the level h, invisible in Cb except through a badly conditioned inverse, is a
#: function of the input history alone (dh/dt = w1 + w2 - 0.2 sqrt(h), time constants
#: 5-200 s), so a long input window gives the network h directly; at 0.2 s that window
#: would need 1000 lags, at 5 s it needs 40 (block-averaging the input over 5 s costs
#: 0.75 % NRMSE on the test record with the exact plant).
BEST_PARAMS = {"n_output_lags": 2, "n_input_lags": 40, "input_delay": 0,
               "hidden_layer_size": 7, "activation": "tanh", "loss": "one_step",
               "sample_time_multiple": 25, "max_nfev": 600, "solver": "normal"}

#: Training data of the best recipe (passed to ``IdentificationConfig``): 100000 samples
#: of 0.2 s (20000 s, 4000 samples at the model's 5 s).
BEST_DATA = {"n_samples": 100_000, "seed": 2}


def fit_paper_model(train, *, random_state=0, **overrides):
    """The paper's 4-7-1 NARX trained by one-step LM on ``train`` (an IODataset).

    Parameters
    ----------
    train : IODataset
        Training record (the paper: 8000 samples).
    random_state : int, default=0
    **overrides
        Any :class:`NARXModel` parameter, replacing :data:`PAPER_PARAMS`.

    Returns
    -------
    NARXModel
    """
    return NARXModel(**{**PAPER_PARAMS, **overrides}, random_state=random_state).fit(train)


def fit_best_model(train=None, *, random_state=0, **overrides):
    """The best-found recipe: :data:`BEST_PARAMS` on :data:`BEST_DATA` by default.

    Parameters
    ----------
    train : IODataset, optional
        Training record at the plant's sample time; by default a fresh identification
        experiment of :data:`BEST_DATA` (MATLAB-style random steps) is simulated.
    random_state : int, default=0
    **overrides
        Any :class:`NARXModel` parameter, replacing :data:`BEST_PARAMS`.

    Returns
    -------
    NARXModel
        Its ``dt_`` is ``sample_time_multiple`` times the data's: resample records with
        :func:`decimate_io` before calling the prediction methods.
    """
    if train is None:
        from cstrctl.data import IdentificationConfig, generate_identification_data

        train = generate_identification_data(IdentificationConfig(**BEST_DATA))
    return NARXModel(**{**BEST_PARAMS, **overrides}, random_state=random_state).fit(train)


#: The model for the NNMPC: at the controller's 0.2 s, 2 output and 2 input lags plus 20
#: block means of 50 samples (200 s of input memory, as the 5-s best model), 24-7-1 tanh,
#: the network predicting the increment y(t+1) - y(t); one-step LM, then LM on the
#: stacked 1..25-step errors of windows every 25 samples (5 s, the horizon over which
#: the level's effect on the gain shows).
CONTROL_PARAMS = {"n_output_lags": 2, "n_input_lags": 2, "input_delay": 0,
                  "input_blocks": (20, 50), "hidden_layer_size": 7, "activation": "tanh",
                  "predict_increment": True, "loss": "k_step", "horizon": 25,
                  "window_stride": 25, "max_nfev": 100, "multistep_max_nfev": 60,
                  "solver": "normal"}

#: Training records of :func:`fit_control_model` (each passed to ``IdentificationConfig``,
#: concatenated as separate segments): MATLAB's 8000 samples (holds 5-20 s) and 50000
#: samples with holds of 5-100 s, long enough for the level to settle at small and large
#: inputs, so Cb and h visit the control region (h down to ~2 at w1 = 0).
CONTROL_DATA = ({"n_samples": 8000, "seed": 0},
                {"n_samples": 50_000, "seed": 10, "hold_max": 100.0})


def concatenate_records(records):
    """Records joined end to end as one IODataset whose segments keep them apart.

    Parameters
    ----------
    records : sequence of IODataset
        Records at the same sample time.

    Returns
    -------
    IODataset
        With ``segment_starts`` at every record's (and every record's own segments')
        start, so no lag window straddles a join.
    """
    from cstrctl.data import IODataset

    starts, offset = [], 0
    for r in records:
        starts += [offset + int(s) for s in getattr(r, "segment_starts", (0,))]
        offset += r.n_samples
    return IODataset(u=np.concatenate([np.ravel(r.u) for r in records]),
                     y=np.concatenate([np.ravel(r.y) for r in records]),
                     dt=records[0].dt, segment_starts=tuple(starts),
                     metadata={"source": "cstrctl.narx.concatenate_records",
                               "records": len(records)})


def fit_control_model(train=None, *, random_state=0, **overrides):
    """The NNMPC's prediction model: :data:`CONTROL_PARAMS` on :data:`CONTROL_DATA`.

    A model at the data's (the controller's) sample time whose block-averaged input
    history carries the slow level ``h``, trained on the horizon's errors on records
    that reach the control region (about 20 s on 2 cores).

    Parameters
    ----------
    train : IODataset or sequence of IODataset, optional
        Training record(s) at the controller's sample time (several are concatenated as
        separate segments); by default the records of :data:`CONTROL_DATA` are simulated.
    random_state : int, default=0
    **overrides
        Any :class:`NARXModel` parameter, replacing :data:`CONTROL_PARAMS`.

    Returns
    -------
    NARXModel
        ``u_past`` of :meth:`NARXModel.predict_horizon` must hold
        ``n_input_history_`` (1002) inputs; the NNMPC keeps that history itself.
    """
    if train is None:
        from cstrctl.data import IdentificationConfig, generate_identification_data

        train = [generate_identification_data(IdentificationConfig(**c))
                 for c in CONTROL_DATA]
    if isinstance(train, list | tuple):
        train = train[0] if len(train) == 1 else concatenate_records(train)
    return NARXModel(**{**CONTROL_PARAMS, **overrides}, random_state=random_state).fit(train)


# ------------------------------------------------------------------ structure sweep
@dataclass(frozen=True)
class SweepResult:
    """Validation errors of NARX models over hidden sizes and lag orders.

    Attributes
    ----------
    rows : tuple of dict
        One per fitted model: ``n_output_lags``, ``n_input_lags``, ``hidden_layer_size``,
        ``n_params``, ``fit_time`` (s), ``train_one_step``, ``val_one_step``,
        ``val_k_step``, ``val_free_run`` (NRMSE) and ``k``.
    criterion : str
        The column minimised by :attr:`best`.
    model_params : dict
        The other :class:`NARXModel` parameters used for every fit.
    """

    rows: tuple
    criterion: str = "val_one_step"
    model_params: dict = field(default_factory=dict)

    @property
    def best(self):
        """The row with the smallest ``criterion``."""
        return min(self.rows, key=lambda r: r[self.criterion])

    def table(self):
        """The rows as a dict of numpy columns."""
        return {key: np.array([r[key] for r in self.rows]) for key in self.rows[0]}

    def summary(self):
        """A fixed-width text table, best row marked with ``*``."""
        cols = ("n_output_lags", "n_input_lags", "hidden_layer_size", "n_params",
                "train_one_step", "val_one_step", "val_k_step", "val_free_run", "fit_time")
        heads = ("na", "nb", "hidden", "params", "train 1-step", "val 1-step",
                 f"val {self.rows[0]['k']}-step", "val free run", "fit (s)")
        lines = ["  " + " ".join(f"{h:>12}" for h in heads)]
        best = self.best
        for r in self.rows:
            cells = [f"{r[c]:>12d}" if isinstance(r[c], int) else f"{r[c]:>12.4g}"
                     for c in cols]
            lines.append(("* " if r is best else "  ") + " ".join(cells))
        lines.append(f"best by {self.criterion}: na={best['n_output_lags']}, "
                     f"nb={best['n_input_lags']}, hidden={best['hidden_layer_size']}")
        return "\n".join(lines)

    def plot(self, ax=None):
        """Validation NRMSE against hidden size, one line per lag order and error kind."""
        import matplotlib.pyplot as plt

        if ax is None:
            _, ax = plt.subplots(figsize=(7, 4))
        tab = self.table()
        orders = sorted({(r["n_output_lags"], r["n_input_lags"]) for r in self.rows})
        for na, nb in orders:
            sel = (tab["n_output_lags"] == na) & (tab["n_input_lags"] == nb)
            h = tab["hidden_layer_size"][sel]
            for key, style in (("val_one_step", "-o"), ("val_k_step", "--s"),
                               ("val_free_run", ":^")):
                ax.semilogy(h, tab[key][sel], style,
                            label=f"na={na}, nb={nb}: {key.removeprefix('val_')}")
        best = self.best
        ax.axvline(best["hidden_layer_size"], color="0.6", lw=0.8)
        ax.set_xlabel("hidden units")
        ax.set_ylabel("validation NRMSE (-)")
        ax.set_title(f"NARX structure sweep (best by {self.criterion})")
        ax.legend(fontsize="small")
        return ax

    def to_dict(self):
        """JSON-serialisable form."""
        return {"rows": list(self.rows), "criterion": self.criterion,
                "model_params": self.model_params}

    def save(self, path):
        """Write as JSON."""
        with open(path, "w") as fh:
            json.dump(self.to_dict(), fh, indent=1)

    @classmethod
    def load(cls, path):
        """Read a JSON file written by :meth:`save`."""
        with open(path) as fh:
            d = json.load(fh)
        return cls(rows=tuple(d["rows"]), criterion=d["criterion"],
                   model_params=d["model_params"])


def hidden_size_sweep(train, validation, *, hidden_sizes=range(1, 16), lag_orders=((2, 2),),
                      k=7, criterion="val_one_step", random_state=0, progress=False,
                      **model_params):
    """Fit a NARX model for every hidden size and lag order; score on a validation record.

    Parameters
    ----------
    train, validation : IODataset
        Records at the data's sample time (e.g. ``data.split()``).
    hidden_sizes : iterable of int, default=range(1, 16)
    lag_orders : iterable of (int, int), default=((2, 2),)
        ``(n_output_lags, n_input_lags)`` pairs.
    k : int, default=7
        Horizon of the k-step error.
    criterion : {'val_one_step', 'val_k_step', 'val_free_run'}, default='val_one_step'
        Column that selects :attr:`SweepResult.best`.
    random_state : int, default=0
    progress : bool, default=False
        Show a tqdm progress bar.
    **model_params
        Other :class:`NARXModel` parameters (loss, sample_time_multiple, ...).

    Returns
    -------
    SweepResult
    """
    import time

    from tqdm.auto import tqdm

    if criterion not in ("val_one_step", "val_k_step", "val_free_run"):
        raise ValueError("`criterion` must be 'val_one_step', 'val_k_step' or "
                         f"'val_free_run'; got {criterion!r}.")
    hidden_sizes = [check_int("hidden_sizes", h, minimum=1) for h in hidden_sizes]
    lag_orders = [(check_int("n_output_lags", a, minimum=1),
                   check_int("n_input_lags", b, minimum=1)) for a, b in lag_orders]
    if not hidden_sizes or not lag_orders:
        raise ValueError("`hidden_sizes` and `lag_orders` must not be empty.")
    m = model_params.get("sample_time_multiple", 1)
    u_tr, y_tr = decimate_io(train.u, train.y, m)
    u_va, y_va = decimate_io(validation.u, validation.y, m)
    rows = []
    grid = [(a, b, h) for a, b in lag_orders for h in hidden_sizes]
    for na, nb, h in tqdm(grid, disable=not progress, desc="NARX sweep"):
        model = NARXModel(na, nb, hidden_layer_size=h, random_state=random_state,
                          **model_params)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            model.fit(train)
        fit_time = time.perf_counter() - t0
        sv = model.score_record(u_va, y_va, k=k)
        st = model.score_record(u_tr, y_tr, k=1)
        rows.append({"n_output_lags": na, "n_input_lags": nb, "hidden_layer_size": h,
                     "n_params": int(model.regressor_.n_params_), "fit_time": fit_time,
                     "train_one_step": st["one_step"], "val_one_step": sv["one_step"],
                     "val_k_step": sv["k_step"], "val_free_run": sv["free_run"], "k": k})
    return SweepResult(rows=tuple(rows), criterion=criterion, model_params=dict(model_params))
