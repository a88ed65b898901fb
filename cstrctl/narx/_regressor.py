"""The scikit-learn estimator on a plain regressor matrix: :class:`NARXRegressor`.

A one-hidden-layer network, first fitted by :class:`sklearn.neural_network.MLPRegressor`
(L-BFGS), then refined from the same weights by Levenberg-Marquardt
(:func:`cstrctl.narx._lm.levenberg_marquardt`, analytic Jacobian of
:mod:`cstrctl.narx._net`). It knows nothing of time series: :class:`cstrctl.narx.NARXModel`
adds the lags and the multi-step training on top, so ``check_estimator`` can pass.
"""

from __future__ import annotations

import numbers
import warnings

import numpy as np

# sklearn.base loads sklearn.exceptions and sklearn.utils.validation anyway
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.validation import check_is_fitted, validate_data

from cstrctl._constants import ACTIVATIONS, LM_SOLVERS
from cstrctl._validate import check_int
from cstrctl.narx import _net
from cstrctl.narx._lm import levenberg_marquardt

__all__ = ["MAX_HIDDEN_UNITS", "MAX_ITERATIONS", "NARXRegressor"]

#: Largest ``hidden_layer_size`` (the paper uses 7; 1000 units already make the LM
#: Jacobian of a 100 000-sample record tens of GB).
MAX_HIDDEN_UNITS = 1000

#: Largest iteration or evaluation budget (``init_max_iter``, ``max_nfev`` and
#: ``NARXModel.multistep_max_nfev``; the presets use at most 600).
MAX_ITERATIONS = 100_000


def _standardise(a, axis=0):
    mean = a.mean(axis=axis)
    scale = a.std(axis=axis)
    scale = np.where(scale > 1e-12 * np.maximum(1.0, np.abs(mean)), scale, 1.0)
    return mean, scale


class NARXRegressor(RegressorMixin, BaseEstimator):
    """One-hidden-layer network regressor: MLPRegressor first, then Levenberg-Marquardt.

    Works on a plain regressor matrix (see :func:`cstrctl.narx.lag_embed`), so it follows
    the scikit-learn estimator contract; :class:`cstrctl.narx.NARXModel` adds the
    time-series layer.

    Parameters
    ----------
    hidden_layer_size : int, default=7
        Number of hidden units (the paper: 7), at most :data:`MAX_HIDDEN_UNITS` (1000).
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
        warning is silenced: it is only a starting point. At most
        :data:`MAX_ITERATIONS` (100 000), as ``max_nfev``.
    max_nfev : int, default=200
        Limit on residual evaluations of the LM refinement (``0`` skips LM).
    tol : float, default=1e-8
        ``ftol``, ``xtol`` and ``gtol`` of ``least_squares``.
    early_stopping : bool, default=False
        Hold out the last ``validation_fraction`` of the rows (as one block, in order)
        and return the LM iterate with the smallest validation MSE, stopping after
        ``n_iter_no_change`` iterations without improvement.
    validation_fraction : float, default=0.25
        Fraction of the rows held out by ``early_stopping``, in ``(0, 1)``.
    n_iter_no_change : int, default=10
        Iterations without a better validation loss after which early stopping stops.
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
    x_mean_, x_scale_ : ndarray, shape ``(n_features_in_,)``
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
        check_int("hidden_layer_size", self.hidden_layer_size, minimum=1,
                  maximum=MAX_HIDDEN_UNITS)
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"`activation` must be one of {ACTIVATIONS}; "
                             f"got {self.activation!r}.")
        for name in ("alpha", "tol"):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, numbers.Real)
                    or not np.isfinite(value) or value < 0):
                raise ValueError(f"`{name}` must be a finite number >= 0; got {value!r}.")
        check_int("init_max_iter", self.init_max_iter, minimum=1, maximum=MAX_ITERATIONS)
        check_int("max_nfev", self.max_nfev, minimum=0, maximum=MAX_ITERATIONS)
        check_int("n_iter_no_change", self.n_iter_no_change, minimum=1)
        if self.solver not in LM_SOLVERS:
            raise ValueError(f"`solver` must be one of {LM_SOLVERS}; got {self.solver!r}.")
        vf = self.validation_fraction
        if isinstance(vf, bool) or not isinstance(vf, numbers.Real) or not 0 < vf < 1:
            raise ValueError(f"`validation_fraction` must be a number in (0, 1); got {vf!r}.")

    def fit(self, X, y):
        """Fit the network to ``X`` (n_samples, n_features) and ``y`` (n_samples,).

        Parameters
        ----------
        X : array_like, shape (n_samples, n_features)
            Regressor matrix (e.g. from :func:`cstrctl.narx.lag_embed`).
        y : array_like, shape (n_samples,)
            Targets.

        Returns
        -------
        self : NARXRegressor
            The fitted estimator.

        Raises
        ------
        ValueError
            On NaN/inf, mismatched lengths, bad parameters, or fewer residuals than
            network parameters (checked before any work).
        """
        return self._fit(X, y)

    def _fit(self, X, y, row_weights=None):
        """``fit`` with optional per-row weights of the LM residuals (NARXModel's
        ``focus_region``): the training rows' squared errors weigh ``row_weights``
        (normalised to mean 1); the MLP initialisation and the validation loss are
        unweighted. Not the public ``sample_weight`` (scikit-learn would then demand
        weight-repetition equivalence of the whole fit)."""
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
        # sklearn.neural_network only when fitting (it pulls in sklearn.model_selection)
        from sklearn.neural_network import MLPRegressor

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
            sw = None
            if row_weights is not None:
                w = np.asarray(row_weights, dtype=float)[:n_tr]
                sw = np.sqrt(w / w.mean())

            def residuals(th):
                r = _net.forward_scaled(th, Xt, n_h, self.activation)[0] - yt
                return r if sw is None else sw * r

            def jacobian(th):
                J = _net.jacobian_scaled(th, Xt, n_h, self.activation)
                return J if sw is None else np.multiply(J, sw[:, None], out=J)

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
        """Network output for ``X`` of shape ``(n_samples, n_features_in_)``.

        Parameters
        ----------
        X : array_like, shape ``(n_samples, n_features_in_)``
            Regressor matrix.

        Returns
        -------
        ndarray, shape (n_samples,)
            The predictions.
        """
        check_is_fitted(self, "coefs_")
        X = validate_data(self, X, reset=False).astype(float, copy=False)
        return self._net().predict(X)

    def jacobian(self, X):
        """Analytic derivatives of the output at ``X``.

        Parameters
        ----------
        X : array_like, shape ``(n_samples, n_features_in_)``
            Regressor matrix.

        Returns
        -------
        d_inputs : ndarray, shape ``(n_samples, n_features_in_)``
            ``d yhat / d X``.
        d_params : ndarray, shape ``(n_samples, n_params_)``
            ``d yhat / d theta`` with ``theta = [W1.ravel(), b1, W2, b2]``
            (standardised-space weights, as in ``coefs_``/``intercepts_``).
        """
        check_is_fitted(self, "coefs_")
        X = validate_data(self, X, reset=False).astype(float, copy=False)
        _, dfdx, dfdt = self._net().predict_with_derivatives(X)
        return dfdx, dfdt
