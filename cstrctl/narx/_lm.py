"""Private Levenberg-Marquardt driver of :mod:`cstrctl.narx`: scipy's MINPACK ``lm``, or the
normal equations (MATLAB's ``trainlm``).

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
                        n_iter_no_change=10, what="the data", solver="minpack",
                        jacobian_out=False):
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
    weight_mask : ndarray of bool, shape (n,), optional
        The entries of ``theta`` that decay (the weights, not the biases); all by default.
    max_nfev, tol : int, float
        Passed to ``least_squares`` (``tol`` as ``ftol``, ``xtol`` and ``gtol``).
    validation : callable or None
        ``theta -> float`` validation loss. If given, the iterate with the smallest
        validation loss is returned and the run stops after ``n_iter_no_change``
        accepted iterates without improvement.
    n_iter_no_change : int
        Accepted iterates without a better validation loss before stopping.
    what : str
        How to name the data in the error message.
    solver : {'minpack', 'normal'}
        ``'minpack'`` calls ``scipy.optimize.least_squares(method='lm')``, which
        factorises the full ``m x n`` Jacobian (unblocked QR) at every iteration.
        ``'normal'`` is the Levenberg-Marquardt iteration of Hagan and Menhaj (1994)
        (MATLAB's ``trainlm``): ``(J^T J + mu I) dx = -J^T r`` solved by Cholesky, with
        ``mu`` divided by 10 after a successful step and multiplied by 10 after a
        failed one. Forming ``J^T J`` is one BLAS product, so it is much faster for tall
        Jacobians with hundreds of parameters (squaring the condition number, as
        ``trainlm`` does).
    jacobian_out : bool, default=False
        Call ``jacobian(theta, out)`` with ``out`` the (m, n) array (C-contiguous) to
        write ``dr/dtheta`` into (or None), saving a copy of a tall Jacobian per
        iteration; the values are the same.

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
    last = {}  # the last residuals: the Jacobian's point was evaluated just before

    def fun(theta):
        if "theta" in last and np.array_equal(theta, last["theta"]):
            return last["r"]
        r = residuals(theta)
        if n_decay:
            r = np.concatenate([r, sqa * theta[idx]])
        last.update(theta=np.array(theta, dtype=float), r=r)
        return r

    state = {"best": np.inf, "x": theta0.copy(), "since": 0, "iter": 0,
             "train": [], "val": [], "best_iter": 0}
    if n_decay:  # one buffer: the data rows are copied in, the weight-decay rows stay
        stacked = np.zeros((n_data_residuals + n_decay, n))
        stacked[n_data_residuals + np.arange(n_decay), idx] = sqa

    def jac(theta):
        if jacobian_out:
            J = jacobian(theta, stacked[:n_data_residuals] if n_decay else None)
        else:
            J = jacobian(theta)
        if n_decay:
            if J.base is not stacked:
                stacked[:n_data_residuals] = J
            J = stacked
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
        if solver == "normal":
            res = _lm_normal(fun, jac, theta0, max_nfev=max_nfev, tol=tol)
        else:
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


def _lm_normal(fun, jac, x0, *, max_nfev, tol, mu=1e-3, mu_dec=0.1, mu_inc=10.0,
               mu_max=1e10):
    """Levenberg-Marquardt on the normal equations (Hagan and Menhaj 1994, ``trainlm``)."""
    x = np.array(x0, dtype=float)
    r = fun(x)
    cost = 0.5 * float(r @ r)
    nfev, njev = 1, 0
    eye = np.eye(x.size)
    g = None
    status, message = 0, "The maximum number of function evaluations is exceeded."
    while nfev < max_nfev:
        J = jac(x)
        njev += 1
        g = J.T @ r
        if np.max(np.abs(g)) <= tol:
            status, message = 1, "`gtol` termination condition is satisfied."
            break
        H = J.T @ J
        accepted = False
        while nfev < max_nfev and mu <= mu_max:
            try:
                step = -np.linalg.solve(H + mu * eye, g)
            except np.linalg.LinAlgError:
                mu *= mu_inc
                continue
            x_new = x + step
            r_new = fun(x_new)
            nfev += 1
            cost_new = 0.5 * float(r_new @ r_new)
            if np.isfinite(cost_new) and cost_new < cost:
                accepted = True
                break
            mu *= mu_inc
        if not accepted:
            if mu > mu_max:
                status, message = 3, "`mu` exceeded its maximum: no decrease found."
            break
        reduction = cost - cost_new
        x_change = float(np.linalg.norm(step))
        x, r, cost = x_new, r_new, cost_new
        mu = max(mu * mu_dec, 1e-20)
        if reduction <= tol * cost:
            status, message = 2, "`ftol` termination condition is satisfied."
            break
        if x_change <= tol * (tol + float(np.linalg.norm(x))):
            status, message = 3, "`xtol` termination condition is satisfied."
            break
    return OptimizeResult(x=x, fun=r, cost=cost, nfev=nfev, njev=njev, status=status,
                          success=status > 0, message=message,
                          optimality=float(np.max(np.abs(g))) if njev else np.nan)
