"""The time-series layer: :class:`NARXModel`, a neural NARX model of a SISO record.

Lag embedding of ``(u, y)`` records (:mod:`cstrctl.narx._embedding`), a model sample time
that is a multiple of the data's, training on one-step error (the
:class:`~cstrctl.narx.NARXRegressor` on the regressor matrix) and on k-step or free-run
error (:mod:`cstrctl.narx._training`), one-step / k-step / free-run predictions, the
controller's horizon prediction with its Jacobian (:mod:`cstrctl.narx._horizon`), scores,
save/load (:mod:`cstrctl.narx._io`) and the conversion to a python-control system
(:mod:`cstrctl.narx._interop`).
"""

from __future__ import annotations

import dataclasses
import numbers

import numpy as np

# sklearn.base loads sklearn.utils.validation anyway
from sklearn.base import BaseEstimator
from sklearn.utils.validation import check_is_fitted

from cstrctl._constants import LOSSES, VALIDATION_METRICS
from cstrctl._threads import single_threaded_blas
from cstrctl._validate import as_float_array, check_int
from cstrctl.data import _check_record
from cstrctl.narx import _horizon, _interop, _io
from cstrctl.narx._embedding import (
    _check_blocks,
    _check_filters,
    _check_history,
    _check_lags,
    _check_tanks,
    _decimate_segments,
    _is_sequence,
    _max_lag,
    _raw_span,
    _unpack_data,
    block_lengths,
    input_features,
    lag_embed,
)
from cstrctl.narx._regressor import MAX_ITERATIONS, NARXRegressor
from cstrctl.narx._rollout import rollout
from cstrctl.narx._training import fit_multistep

__all__ = ["MAX_HORIZON", "NARXModel", "nrmse"]

#: Largest ``n_init`` (each initialisation is a full training).
MAX_INIT = 100

#: Largest ``horizon`` of the multi-step losses (the control model uses 25; the
#: sensitivities of a window grow with horizon x parameters).
MAX_HORIZON = 1000


def nrmse(y, yhat, start=0):
    """Normalised RMSE ``sqrt(mean((y - yhat)**2)) / std(y)`` over ``[start:]``.

    Parameters
    ----------
    y, yhat : array_like, shape (n_samples,)
        Measured and predicted outputs.
    start : int, default=0
        First sample scored (predictions copied from ``y`` are skipped this way).

    Returns
    -------
    float
        0 for a perfect prediction, 1 for predicting the mean.
    """
    y = np.asarray(y, dtype=float).ravel()[start:]
    yhat = np.asarray(yhat, dtype=float).ravel()[start:]
    return float(np.sqrt(np.mean((y - yhat) ** 2)) / np.std(y))


# ------------------------------------------------------------------ the NARX model
def _finite_number(value):
    """Whether `value` is a finite real number (not a bool)."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) \
        and bool(np.isfinite(value))


class NARXModel(BaseEstimator):
    """Neural NARX model of a SISO record, with one-step, k-step and free-run training.

    Parameters
    ----------
    n_output_lags, n_input_lags, input_delay : int, default=2, 2, 0
        ``na``, ``nb``, ``nk`` of the lag convention (:mod:`cstrctl.narx`);
        ``max_lag_ = max(na, nb + nk)``. Each at most ``MAX_LAG`` (10 000), as the input
        history ``nb + nk + n_blocks * block_length``.
    hidden_layer_size : int, default=7
        Hidden units, at most 1000 (see :class:`NARXRegressor`).
    activation : {'tanh', 'logistic'}, default='tanh'
        Hidden activation.
    alpha : float, default=1e-4
        L2 weight decay (see :class:`NARXRegressor`), with the same weight in every
        stage.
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
        Window length of the multi-step losses (``N2 = 7`` of the controller), at most
        :data:`MAX_HORIZON` (1000).
    window_stride : int, default=1
        Spacing of window starts for ``'k_step'``.
    sample_time_multiple : int, default=1
        The model's sample time is ``dt_ = sample_time_multiple * data dt``; records
        are resampled by :func:`cstrctl.data.decimate_io` (outputs sampled, inputs
        block-averaged).
        Records passed to the prediction methods must be at ``dt_``.
    init_max_iter : int, default=200
        Iterations of the initial ``MLPRegressor`` fit, at most 100 000.
    max_nfev : int, default=200
        LM residual evaluations of the one-step refinement, at most 100 000.
    multistep_max_nfev : int, default=100
        LM residual evaluations of the multi-step stage, at most 100 000.
    tol : float, default=1e-8
        Tolerance of every LM stage.
    early_stopping : bool, default=False
        Keep the last ``validation_fraction`` of the (resampled) record as a validation
        block: each LM stage returns the iterate with the smallest validation loss (of
        that stage's kind) and stops after ``n_iter_no_change`` iterations without
        improvement.
    validation_fraction : float, default=0.25
        Fraction of the record held out by ``early_stopping``, in ``(0, 1)``.
    n_iter_no_change : int, default=10
        Iterations without a better validation loss after which early stopping stops.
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
    input_filters : sequence of float, optional
        Time constants (samples at the model's sample time) of first-order low-pass
        filters of ``u`` given to the network after the block means, e.g.
        ``(100, 250, 500, 1000)`` at 0.2 s (20-200 s): an input memory of a few
        regressors that weighs the recent past most. Each is a normalised exponential
        FIR kernel over the ``filter_length`` most recent raw inputs (a fixed linear map
        of the input history, as the block means: see
        :func:`cstrctl.narx._embedding.filter_weights`), with every loss.
    filter_length : int, optional
        Length of the filters' kernels (samples, at most ``MAX_LAG``); default
        ``ceil(3 * max(input_filters))``. It is part of the input history; ignored
        without ``input_filters``.
    input_tanks : sequence of (float, float), optional
        Tank filters of ``u`` given to the network after the filtered inputs, one
        regressor each: pairs ``(tau_1, c)``, the outflow ``q`` of a gravity-drained
        tank fed by ``u + c`` whose time constant ``2 (q + c) / b**2`` (samples) is
        ``tau_1`` at ``q = 1`` (:func:`cstrctl.narx._embedding.tank_features`); ``q = u``
        at a steady input. E.g. ``((275.0, 0.1),)`` at 0.2 s is the mass balance of the
        plant's level (``dh/dt = w1 + w2 - 0.2 sqrt(h)``: 55 s at ``w1 = 1``). A
        nonlinear input memory whose time constant follows the level's, which no
        linear filter can; each filter runs over the ``tank_length`` most recent
        inputs from the steady state of the oldest.
    tank_length : int, optional
        Window of the tank filters (samples, 2 to ``MAX_LAG``); default
        ``ceil(8 * max(tau_1))``. It is part of the input history; ignored without
        ``input_tanks``.
    n_init : int, default=1
        Initialisations trained (``random_state``, ``random_state + 1``, ... for an int
        seed), at most 100; the one kept has the smallest free-run (simulation) NRMSE
        over the validation block with ``early_stopping``, else over the training
        record, each continuous part simulated from its measured initial outputs. A
        one-step fit's free run swings with the initial weights; this picks by what the
        controller and the validation use.
    focus_region : (float, float), optional
        ``(u_min, y_min)``: the one-step LM weighs the squared error of a training row
        ``focus_weight`` times more when its newest input ``u(t-nk)`` is at least
        ``u_min`` and its newest output ``y(t)`` at least ``y_min`` (the region the
        controller works in). Why: the increments of the fast dynamics at small inputs
        (the level near empty, 1/h up to 1000 times larger) dominate an unweighted fit,
        while a free run's steady state sits where the small increments of the control
        region cross zero (see :data:`cstrctl.narx.CONTROL_PARAMS`). Needs
        ``loss='one_step'`` (and no free-run early stopping); the initialisation, the
        validation loss and the ``n_init`` choice are unweighted.
    focus_weight : float, default=100.0
        The weight of the rows inside ``focus_region`` (the others weigh 1), > 0.
    output_floor : float, optional
        The one-step LM leaves out the training rows whose newest output ``y(t)`` is
        below it (weight 0; the initialisation, the validation loss and the ``n_init``
        choice still see them). Why: near an empty tank a record's increments are up to
        1000 times the control region's (``Cb`` falls by up to 10 mol/l in one 0.2-s
        sample at ``h < 1``), so a few hundred such rows decide an LM fit of the
        increments. Needs ``loss='one_step'`` (and no free-run early stopping), as
        ``focus_region``.
    random_state : int, RandomState instance or None, default=None
        Seeds the initial weights.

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
        long): ``input_delay + max(n_input_lags + n_blocks * block_length,
        filter_length)``.
    optimize_result_ : OptimizeResult
        Result of the last LM stage (multi-step if ``loss != 'one_step'``).
    n_train_samples_ : int
        Samples (at ``dt_``) used for training, validation block excluded.
    init_scores_ : ndarray, shape (n_init,) or (0,)
        The free-run NRMSE of each initialisation (empty for ``n_init = 1``).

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
                 input_blocks=None, input_filters=None, filter_length=None,
                 input_tanks=None, tank_length=None, n_init=1, focus_region=None,
                 focus_weight=100.0, output_floor=None, random_state=None):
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
        self.input_filters = input_filters
        self.filter_length = filter_length
        self.input_tanks = input_tanks
        self.tank_length = tank_length
        self.n_init = n_init
        self.focus_region = focus_region
        self.focus_weight = focus_weight
        self.output_floor = output_floor
        self.random_state = random_state

    # ---------------------------------------------------------------- fitting
    def _blocks(self):
        return _check_blocks(self.input_blocks)

    def _filters(self):
        return _check_filters(self.input_filters, self.filter_length)

    def _tanks(self):
        return _check_tanks(self.input_tanks, self.tank_length)

    def _n_inputs(self):
        """Network inputs: output lags, dense input lags, block means, filtered inputs,
        tank outflows."""
        filters, tanks = self._filters(), self._tanks()
        return (self.n_output_lags + self.n_input_lags + len(block_lengths(self._blocks()))
                + (len(filters[0]) if filters else 0) + (len(tanks[0]) if tanks else 0))

    def _input_features(self, u):
        """Every input regressor of a record at the model's sample time."""
        return input_features(u, self.n_input_lags, self.input_delay, self._blocks(),
                              self._filters(), self._tanks())

    @property
    def n_initial_samples(self):
        """Samples (at the model's sample time) before the first prediction: ``max_lag_``
        from the parameters alone, before any fit."""
        return _max_lag(self.n_output_lags, self.n_input_lags, self.input_delay,
                        self._blocks(), self._filters(), self._tanks())

    @property
    def n_network_inputs(self):
        """Inputs of the network: output lags, input lags, block means, filtered inputs,
        tank outflows."""
        return self._n_inputs()

    def _focus(self):
        """``(u_min, y_min, weight)`` of ``focus_region`` / ``focus_weight``, or None."""
        w = self.focus_weight
        if not _finite_number(w) or w <= 0:
            raise ValueError(f"`focus_weight` must be a finite number > 0; got {w!r}.")
        region = self.focus_region
        if region is None:
            return None
        if not _is_sequence(region, 2) or not all(_finite_number(v) for v in region):
            raise ValueError("`focus_region` must be None or a pair of finite numbers "
                             f"(u_min, y_min); got {region!r}.")
        self._check_one_step_weighting("focus_region")
        return float(region[0]), float(region[1]), float(w)

    def _output_floor(self):
        """``output_floor`` checked (a finite number or None)."""
        floor = self.output_floor
        if floor is None:
            return None
        if not _finite_number(floor):
            raise ValueError(f"`output_floor` must be None or a finite number; got "
                             f"{floor!r}.")
        self._check_one_step_weighting("output_floor")
        return float(floor)

    def _check_one_step_weighting(self, name):
        """Row weights (`name`) act on the one-step LM fit only: raise unless that is the
        fit (``loss='one_step'`` without free-run early stopping)."""
        if self.loss != "one_step" or (self.early_stopping
                                       and self.validation_metric == "free_run"):
            raise ValueError(f"`{name}` weighs the one-step LM fit only: it needs "
                             "loss='one_step' without free-run early stopping; got "
                             f"loss={self.loss!r}, early_stopping={self.early_stopping!r}, "
                             f"validation_metric={self.validation_metric!r}.")

    def _row_weights(self, u, y, rows_t):
        """Weights of the regressor rows predicting ``y[rows_t]`` (None: unweighted)."""
        focus, floor = self._focus(), self._output_floor()
        if focus is None and floor is None:
            return None
        weights = np.ones(rows_t.size)
        if focus is not None:
            u_min, y_min, w = focus
            newest_u = u[rows_t - 1 - self.input_delay]
            inside = (newest_u >= u_min) & (y[rows_t - 1] >= y_min)
            weights = np.where(inside, w, 1.0)
        if floor is not None:
            weights[y[rows_t - 1] < floor] = 0.0
            if not np.any(weights > 0):
                raise ValueError(
                    f"`output_floor` = {floor:g} leaves no training row: every y(t - 1) of "
                    f"the regressor rows is below it (largest {np.max(y[rows_t - 1]):.4g}).")
        return weights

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
        check_int("horizon", self.horizon, minimum=1, maximum=MAX_HORIZON)
        check_int("window_stride", self.window_stride, minimum=1)
        check_int("sample_time_multiple", self.sample_time_multiple, minimum=1)
        check_int("multistep_max_nfev", self.multistep_max_nfev, minimum=0,
                  maximum=MAX_ITERATIONS)
        if self.validation_metric not in VALIDATION_METRICS:
            raise ValueError(f"`validation_metric` must be one of {VALIDATION_METRICS}; "
                             f"got {self.validation_metric!r}.")
        for name in ("difference_inputs", "predict_increment"):
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise TypeError(f"`{name}` must be a bool; got {getattr(self, name)!r}.")
        _check_history(nb, nk, self._blocks(), self._filters(), self._tanks())
        check_int("n_init", self.n_init, minimum=1, maximum=MAX_INIT)
        self._focus()
        self._output_floor()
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
        self : NARXModel
            The fitted model.

        Raises
        ------
        TypeError
            A parameter of the wrong type, or a dataset given with ``y``/``dt``.
        ValueError
            Bad parameters (including the bounds above), NaN/inf, mismatched lengths, or
            too few samples for the lags and the network (all checked before training).

        Notes
        -----
        BLAS runs one thread during the fit (:func:`cstrctl._threads.single_threaded_blas`):
        the same data and ``random_state`` give the same weights on any machine and core
        count (a threaded BLAS sum rounds with the thread count, and multi-step training
        amplifies the round-off), and these small matrices are faster on one thread.
        """
        with single_threaded_blas():
            return self._fit(data, y, dt)

    def _fit(self, data, y, dt):
        na, nb, nk = self._check_params()
        u, y, data_dt, seg_starts = _unpack_data(data, y, dt)
        m = self.sample_time_multiple
        u, y, seg = _decimate_segments(u, y, seg_starts, m)
        blocks, filters, tanks = self._blocks(), self._filters(), self._tanks()
        max_lag = _max_lag(na, nb, nk, blocks, filters, tanks)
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
                              input_blocks=blocks, input_filters=self.input_filters,
                              filter_length=self.filter_length,
                              input_tanks=self.input_tanks, tank_length=self.tank_length)
        # rows whose lag window straddles a restart of the plant are dropped
        rows_t = np.arange(max_lag, y.size)
        keep = rows_t - seg[0][rows_t] >= max_lag
        X, target, rows_t = X[keep], target[keep], rows_t[keep]
        if not np.any(rows_t < n_tr):
            raise ValueError(
                f"no training row: max_lag = {max_lag} samples at the model sample time "
                f"exceeds every segment of the training records (longest "
                f"{int(np.max(np.arange(y.size) - seg[0])) + 1} samples after resampling "
                f"by {m}); give longer records or a shorter input memory.")
        transform, skip = self._structure()
        if skip is not None:
            target = target - X @ skip
        if transform is not None:
            X = X @ transform
        n_tr_rows = int(np.sum(rows_t < n_tr))
        weights = self._row_weights(u, y, rows_t)
        self.dt_ = float(data_dt * m)
        self.data_dt_ = float(data_dt)
        self.max_lag_ = max_lag
        self.n_input_history_ = nk + _raw_span(nb, blocks, filters, tanks)
        self.n_train_samples_ = int(n_tr)
        best = None
        scores = []
        for seed in self._init_seeds():
            result = self._fit_once(seed, X, target, n_tr_rows, n_val, u, y, n_tr, seg,
                                    model_level, h, weights)
            if self.n_init == 1:
                best = (0.0, self.regressor_, result)
                break
            # the simulation error of the validation block, or of the training record
            lo, hi = (n_tr, y.size) if n_val else (0, n_tr)
            score = self._segment_free_run(u, y, seg, lo, hi)
            scores.append(score)
            if best is None or score < best[0]:
                best = (score, self.regressor_, result)
        _, self.regressor_, result = best
        self.__dict__.pop("_horizon_cache", None)
        self.init_scores_ = np.array(scores)
        self.optimize_result_ = result
        return self

    def _init_seeds(self):
        """``random_state`` of each initialisation: ``r, r + 1, ...`` for an int ``r``."""
        n = self.n_init  # checked by _check_params
        r = self.random_state
        if isinstance(r, numbers.Integral) and not isinstance(r, bool):
            return [int(r) + i for i in range(n)]
        return [r] * n  # a RandomState advances, None draws fresh weights

    def _segment_free_run(self, u, y, seg, lo, hi):
        """Free-run NRMSE over samples ``[lo, hi)``, each continuous part simulated from
        its measured initial outputs (NaN-free: a diverging run scores ``inf``)."""
        starts = np.unique(seg[0][lo:hi])
        err, ref = [], []
        m = self.max_lag_
        for a in starts:
            a0, b = max(int(a), lo), min(int(seg[1][a]), hi)
            if b - a0 <= m:
                continue
            with np.errstate(all="ignore"):
                sim = self.simulate(u[a0:b], y[a0:a0 + m])
            err.append(sim[m:] - y[a0 + m:b])
            ref.append(y[a0 + m:b])
        if not err:
            return np.inf
        e, r = np.concatenate(err), np.concatenate(ref)
        score = float(np.sqrt(np.mean(e * e)) / np.std(r))
        return score if np.isfinite(score) else np.inf

    def _fit_once(self, seed, X, target, n_tr_rows, n_val, u, y, n_tr, seg, model_level, h,
                  weights=None):
        """One initialisation's training; sets ``regressor_``, returns the LM result."""
        multi = self.loss != "one_step"
        max_lag = self.max_lag_
        reg = self._make_regressor(early_stopping=False).set_params(random_state=seed)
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
        reg._fit(X_fit, t_fit, None if weights is None else weights[:t_fit.size])
        result = reg.optimize_result_
        self.regressor_ = reg
        if multi and self.multistep_max_nfev:
            result = fit_multistep(self, u, y, n_tr, max_lag, seg, h, self.multistep_max_nfev)
        elif model_level and self.max_nfev:
            result = fit_multistep(self, u, y, n_tr, max_lag, seg, 1, self.max_nfev)
        return result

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
        U = self._input_features(u)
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
        y_init : array_like, shape ``(max_lag_,)``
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
        na = self.n_output_lags
        n = u.size
        yhat = np.empty(max(n, self.max_lag_))
        yhat[:self.max_lag_] = y_init
        Ay, Au, ly = A[:na], A[na:], lin[:na]
        # the input part of the hidden pre-activation for every target t, in one product
        U = self._input_features(u)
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
        u_past : array_like, shape ``(>= n_input_history_,)``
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
        return _horizon.predict_horizon(self, y_past, u_past, u_future)

    def prepare_horizon(self, y_past, u_past, n_future):
        """The per-step part of :meth:`predict_horizon`, for many plans from one past.

        A predictive controller evaluates several planned input sequences from the same
        measured past each step; the past inputs' part of the prediction (with
        ``input_blocks``, hundreds of raw lags) is the same for all of them, so it is
        computed here once and reused by every :meth:`HorizonContext.predict
        <cstrctl.narx.HorizonContext.predict>` of the step.
        ``prepare_horizon(y_past, u_past, N).predict(u_future)`` equals
        ``predict_horizon(y_past, u_past, u_future)`` to round-off.

        Parameters
        ----------
        y_past : array_like, shape (>= n_output_lags,)
            Measured outputs, most recent last (``y_past[-1] = y(k)``); copied.
        u_past : array_like, shape (>= ``n_input_history_``,)
            Past inputs, most recent last (``u_past[-1] = u(k-1)``); copied, so the
            caller may update its history in place afterwards.
        n_future : int
            Horizon ``N``, the length of every planned input sequence.

        Returns
        -------
        HorizonContext
            ``predict(u_future) -> (yhat, dyhat_du)`` as :meth:`predict_horizon`.

        Examples
        --------
        >>> rng = np.random.default_rng(1)
        >>> u = np.repeat(rng.uniform(-1, 1, 40), 5)
        >>> y = np.zeros(u.size)
        >>> for t in range(1, u.size):
        ...     y[t] = 0.7 * y[t - 1] + 0.2 * u[t - 1]
        >>> model = NARXModel(n_output_lags=1, n_input_lags=1, hidden_layer_size=2,
        ...                   random_state=0).fit(u, y, dt=1.0)
        >>> context = model.prepare_horizon(y[:50], u[:49], 3)
        >>> plan = np.array([0.5, 0.5, 0.2])
        >>> yhat, dy = context.predict(plan)
        >>> bool(np.allclose(yhat, model.predict_horizon(y[:50], u[:49], plan)[0]))
        True
        """
        return _horizon.prepare_horizon(self, y_past, u_past, n_future)

    # ------------------------------------------------------------ python-control
    def to_iosystem(self, name=None):
        """The fitted model as a discrete-time ``control.NonlinearIOSystem`` (free run).

        The state is the model's lag window at time ``k``,
        ``x(k) = [y(k-1), ..., y(k-na), u(k-1), ..., u(k-n_input_history_)]`` (the past
        outputs, then the input history the input lags and the block means of
        ``input_blocks`` are formed from); the input is ``u``, the output ``yhat(k) =
        f(x(k))`` without direct feedthrough, and the sample time ``dt_``. From
        :meth:`iosystem_state` of ``y[:max_lag_]``, ``u[:max_lag_]`` and driven by
        ``u[max_lag_:]``, ``control.input_output_response`` gives
        ``simulate(u, y[:max_lag_])[max_lag_:]``, so the model can be connected with
        ``control.interconnect``. See :func:`cstrctl.narx._interop.to_iosystem`.

        Parameters
        ----------
        name : str, optional
            Name of the system (python-control's default when omitted).

        Returns
        -------
        control.NonlinearIOSystem
            One input ``u``, one output ``yhat``, states ``y_lag1, ..., y_lag{na},
            u_lag1, ..., u_lag{n_input_history_}``, ``dt = dt_``.

        Raises
        ------
        sklearn.exceptions.NotFittedError
            If the model is not fitted.

        Examples
        --------
        >>> import control
        >>> rng = np.random.default_rng(0)
        >>> u = np.repeat(rng.uniform(-1, 1, 30), 10)
        >>> y = np.zeros(u.size)
        >>> for t in range(1, u.size):
        ...     y[t] = 0.8 * y[t - 1] + 0.3 * np.tanh(u[t - 1])
        >>> model = NARXModel(1, 1, hidden_layer_size=2, random_state=0).fit(u, y, dt=1.0)
        >>> sys = model.to_iosystem(name="narx")
        >>> m = model.max_lag_
        >>> resp = control.input_output_response(
        ...     sys, np.arange(u.size - m), u[m:], model.iosystem_state(y[:m], u[:m]))
        >>> bool(np.allclose(resp.outputs, model.simulate(u, y[:m])[m:], atol=1e-12))
        True
        """
        return _interop.to_iosystem(self, name=name)

    def iosystem_state(self, y_past, u_past):
        """The state of :meth:`to_iosystem` at time ``k`` from the record before ``k``.

        Parameters
        ----------
        y_past : array_like, shape (>= n_output_lags,)
            Outputs up to ``y(k-1)``, most recent last.
        u_past : array_like, shape ``(>= n_input_history_,)``
            Inputs up to ``u(k-1)``, most recent last.

        Returns
        -------
        ndarray, shape ``(n_output_lags + n_input_history_,)``
            ``[y(k-1), ..., y(k-na), u(k-1), ..., u(k-n_input_history_)]``.

        Raises
        ------
        ValueError
            If a record is too short or not finite.
        """
        check_is_fitted(self, "regressor_")
        return _interop.iosystem_state(self, y_past, u_past)

    # ---------------------------------------------------------------- scores
    def score_record(self, u, y, *, k=7):
        """NRMSE of one-step, ``k``-step and free-run predictions, and of persistence.

        Each error is computed over the samples the prediction does not copy from ``y``
        (``start = max_lag_ + k - 1``; free run: ``max_lag_``), normalised by the std of
        ``y`` over the same samples. Persistence predicts ``yhat[t] = y[t-k]``.

        Parameters
        ----------
        u, y : array_like, shape (n_samples,) or (n_samples, 1)
            Record at the model's sample time ``dt_``.
        k : int, default=7
            Horizon of the k-step error.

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
        """Write the fitted model to ``path`` (npz with arrays + JSON metadata, no pickle).

        The format (version :data:`cstrctl.narx._io.FORMAT_VERSION`) is described in
        :mod:`cstrctl.narx._io`.

        Parameters
        ----------
        path : str or os.PathLike
            Target file.

        Raises
        ------
        sklearn.exceptions.NotFittedError
            If the model is not fitted.
        """
        _io.save_model(self, path)

    @classmethod
    def load(cls, path):
        """Read a model written by :meth:`save`.

        Parameters
        ----------
        path : str or os.PathLike
            A file written by :meth:`save`.

        Returns
        -------
        NARXModel
            The fitted model, ready to predict.

        Raises
        ------
        ValueError
            If the file is not a cstrctl NARX model file, is corrupt, or has an
            unsupported format version.
        """
        return _io.load_model(cls, path)
