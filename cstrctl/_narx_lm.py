"""Private Levenberg-Marquardt driver of :mod:`cstrctl.narx` (scipy's MINPACK ``lm``).

Adds to :func:`scipy.optimize.least_squares` what network training needs: weight decay
as extra residuals ``sqrt(alpha) * w``, a check that there are at least as many residuals
as parameters, and early stopping on a validation loss evaluated at every accepted
iterate (MINPACK evaluates the Jacobian once per accepted step, which is where we look).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import OptimizeResult, least_squares

__all__ = ["levenberg_marquardt"]


class _EarlyStop(Exception):
    """Raised inside the Jacobian callback to leave MINPACK early."""


def levenberg_marquardt(residuals, jacobian, theta0, *, n_data_residuals, alpha=0.0,
                        weight_mask=None, max_nfev=200, tol=1e-8, validation=None,
                        n_iter_no_change=10, what="the data"):
    """Minimise ``0.5 * (||r(theta)||**2 + alpha * ||theta[weight_mask]||**2)`` by LM.

    Parameters
    ----------
    residuals, jacobian : callable
        ``theta -> r`` (m,) and ``theta -> dr/dtheta`` (m, n).
    theta0 : ndarray, shape (n,)
        Starting point.
    n_data_residuals : int
        ``m``, checked against ``n`` before any work.
    alpha : float
        Weight-decay coefficient; ``sqrt(alpha) * theta[weight_mask]`` is appended.
    max_nfev, tol : int, float
        Passed to ``least_squares`` (``tol`` as ``ftol``, ``xtol`` and ``gtol``).
    validation : callable or None
        ``theta -> float`` validation loss. If given, the iterate with the smallest
        validation loss is returned and the run stops after ``n_iter_no_change``
        accepted iterates without improvement.
    what : str
        How to name the data in the error message.

    Returns
    -------
    OptimizeResult
        ``least_squares``'s result (``x`` replaced by the best validation iterate when
        early stopping), plus ``n_iter`` (Jacobian evaluations), ``train_loss`` and
        ``validation_loss`` histories (per accepted iterate) and ``best_iter``.
    """
    theta0 = np.asarray(theta0, dtype=float)
    n = theta0.size
    mask = np.ones(n, dtype=bool) if weight_mask is None else weight_mask
    n_decay = int(mask.sum()) if alpha > 0 else 0
    if n_data_residuals + n_decay < n:
        raise ValueError(
            f"too few samples in {what}: n_samples = {n_data_residuals} residuals"
            + (f" (+{n_decay} weight-decay terms)" if n_decay else "")
            + f" for {n} parameters; Levenberg-Marquardt needs at least as many residuals "
            "as parameters (use more data, fewer hidden units or alpha > 0).")
    sqa = np.sqrt(alpha)
    idx = np.flatnonzero(mask)

    def fun(theta):
        r = residuals(theta)
        if n_decay:
            r = np.concatenate([r, sqa * theta[idx]])
        return r

    state = {"best": np.inf, "x": theta0.copy(), "since": 0, "iter": 0,
             "train": [], "val": [], "best_iter": 0}

    def jac(theta):
        J = jacobian(theta)
        if n_decay:
            D = np.zeros((n_decay, n))
            D[np.arange(n_decay), idx] = sqa
            J = np.vstack([J, D])
        r = fun(theta)
        state["train"].append(0.5 * float(r @ r))
        if validation is not None:
            v = float(validation(theta))
            state["val"].append(v)
            if v < state["best"]:
                state.update(best=v, x=theta.copy(), since=0, best_iter=state["iter"])
            else:
                state["since"] += 1
            state["iter"] += 1
            if state["since"] >= n_iter_no_change:
                raise _EarlyStop
        else:
            state["iter"] += 1
        return J

    try:
        res = least_squares(fun, theta0, jac=jac, method="lm", max_nfev=max_nfev,
                            ftol=tol, xtol=tol, gtol=tol)
    except _EarlyStop:
        x = state["x"]
        r = fun(x)
        res = OptimizeResult(x=x, fun=r, cost=0.5 * float(r @ r), success=True,
                             status=-2, nfev=None, njev=state["iter"],
                             message="Early stopping: the validation loss did not improve "
                                     f"for {n_iter_no_change} iterations.")
    else:
        if validation is not None:
            v = float(validation(res.x))
            state["val"].append(v)
            if v <= state["best"]:
                state.update(best=v, x=res.x.copy(), best_iter=state["iter"])
            if state["x"] is not res.x and not np.array_equal(state["x"], res.x):
                res.x = state["x"]
                res.fun = fun(res.x)
                res.cost = 0.5 * float(res.fun @ res.fun)
                res.message += " (returned the iterate with the best validation loss)"
    res.jac = None  # large and easy to recompute; keep the result light
    res.n_iter = state["iter"]
    res.train_loss = np.asarray(state["train"])
    res.validation_loss = np.asarray(state["val"])
    res.best_iter = state["best_iter"]
    return res
