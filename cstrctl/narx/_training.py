"""Multi-step training of :class:`cstrctl.narx.NARXModel`: Levenberg-Marquardt on the
k-step or free-run errors of windows, with the Jacobian propagated through the recursion
(forward sensitivities, :func:`cstrctl.narx._rollout.rollout`), and early stopping on a
validation block.

Functions of the model being fitted (they read its parameters and its one-step
regressor); :meth:`NARXModel.fit` calls :func:`fit_multistep`.
"""

from __future__ import annotations

import numpy as np

from cstrctl.narx import _net
from cstrctl.narx._lm import levenberg_marquardt
from cstrctl.narx._rollout import rollout

__all__ = ["fit_multistep"]


def _windows(model, n_first, n_stop, max_lag, seg, h):
    """Window starts within samples [n_first, n_stop) for the multi-step loss.

    A window lies inside one continuous segment and starts ``max_lag`` samples after
    the segment's start.
    """
    lo = max(n_first, max_lag)
    step = {"free_run": h, "k_step": model.window_stride}.get(model.loss, 1)
    seg_start, seg_stop = seg
    starts = []
    for a in np.unique(seg_start[lo:n_stop]):
        first = max(lo, a + max_lag)
        stop = min(n_stop, int(seg_stop[a]))
        starts.append(np.arange(first, stop - h + 1, step))
    return np.concatenate(starts) if starts else np.zeros(0, dtype=int)


def fit_multistep(model, u, y, n_tr, max_lag, seg, h, max_nfev):
    """LM on the stacked 1..h-step errors of windows of the training samples ``[0, n_tr)``.

    Starts from the weights of ``model.regressor_`` and writes the final weights back to
    it. Samples from ``n_tr`` on form the validation block (early stopping), watched by
    the windows' own loss or, with ``validation_metric='free_run'``, by free runs.

    Parameters
    ----------
    model : NARXModel
        The model being fitted (its one-step regressor already fitted).
    u, y : ndarray, shape (n,)
        The record at the model's sample time.
    n_tr : int
        Training samples; the rest is the validation block.
    max_lag : int
        Initial samples a prediction needs.
    seg : (ndarray, ndarray)
        Per sample, the start and stop of its continuous segment.
    h : int
        Window length (1 for a one-step LM run at this layer).
    max_nfev : int
        LM residual evaluations.

    Returns
    -------
    scipy.optimize.OptimizeResult
        The LM result (see :func:`cstrctl.narx._lm.levenberg_marquardt`).
    """
    na = model.n_output_lags
    net0 = model._fitted_net()
    U = model._input_features(u)
    starts = _windows(model, 0, n_tr, max_lag, seg, h)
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

    def jacobian(th, out):
        if out is not None:
            out = out.reshape(starts.size, h, -1)  # a view: `out` is C-contiguous
        _, S = rollout(net0.with_theta(th), y, U, starts, h, na, sensitivities=True,
                       out=out)
        J = S.reshape(n_res, -1)  # a view: S is contiguous
        J *= w
        return J

    validation = None
    vstarts = _windows(model, n_tr, y.size, max_lag, seg, h) if n_tr < y.size else ()
    if n_tr < y.size and model.validation_metric == "free_run":
        validation = _free_run_validation(model, net0, u, y, U, n_tr, max_lag, seg)
    elif len(vstarts):
        vtarget = y[vstarts[:, None] + np.arange(h)]

        def validation(th):
            pred, _ = rollout(net0.with_theta(th), y, U, vstarts, h, na)
            e = (pred - vtarget) / net0.y_scale
            return float(np.mean(e * e))

    n_in = net0.n_inputs
    result = levenberg_marquardt(
        residuals, jacobian, net0.theta, n_data_residuals=n_res, alpha=model.alpha,
        weight_mask=_net.weight_mask(n_in, model.hidden_layer_size),
        max_nfev=max_nfev, tol=model.tol, validation=validation,
        n_iter_no_change=model.n_iter_no_change, what="the multi-step windows",
        solver=model.solver, jacobian_out=True)
    model.regressor_._set_weights(result.x, n_in)
    return result


def _free_run_validation(model, net0, u, y, U, n_tr, max_lag, seg):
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
                              model.n_output_lags)
            e = (pred[0] - y[first:stop]) / net0.y_scale
            sq += float(e @ e)
            count += e.size
        return sq / max(count, 1)

    return validation
