"""The NNMPC's whole Gauss-Newton solve in one compiled call (numba, the ``fast`` extra).

:func:`cstrctl.controllers._optimisers.gauss_newton` with the NARX horizon prediction of
:mod:`cstrctl.narx._kernel` and the box QP of :mod:`cstrctl.controllers._qp` inlined:
the same iterations, damping, acceptance and stopping rules, on the cost of
:class:`~cstrctl.controllers._cost.HorizonCost` with the output bias added to the
predictions. Why compiled: with the prediction and the QP compiled, a Python solve still
spends most of its time in some 40 numpy calls per iteration on vectors of two moves
(measured on a five-iteration solve of the block-mean control model, ``BLOCK_PARAMS``:
166 us in Python, 15 us in one compiled call; with the tank model each iteration costs
4-5 us compiled, ``benchmarks/bench_nnmpc_speed.py`` prints the step times).
Its plans equal the Python optimiser's to round-off (tests/test_mpc.py); without numba
the NNMPC runs the Python optimiser.
"""

from __future__ import annotations

import functools

import numpy as np

from cstrctl._compiled import compiled
from cstrctl.controllers._qp import _box_qp_loops
from cstrctl.narx._kernel import _recursion

__all__ = ["STATUS_MESSAGES", "gauss_newton_kernel"]

#: ``(success, status, message)`` of each return code of the kernel.
STATUS_MESSAGES = ((True, 0, "converged"), (True, 0, "no further decrease"),
                   (False, 1, "iteration limit reached"))


def _residuals(yhat, v, r_track, u_prev, N1, sqrt_rho, e):
    n = r_track.size
    for i in range(n):
        e[i] = r_track[i] - yhat[N1 - 1 + i]
    e[n] = sqrt_rho * (v[0] - u_prev)
    for j in range(1, v.size):
        e[n + j] = sqrt_rho * (v[j] - v[j - 1])


def _jacobian(dy, Nu, N1, sqrt_rho, jac):
    n = jac.shape[0] - Nu
    N2 = dy.shape[1]
    for i in range(n):
        row = N1 - 1 + i
        for j in range(Nu - 1):
            jac[i, j] = -dy[row, j]
        s = 0.0
        for m in range(Nu - 1, N2):  # the held last move
            s += dy[row, m]
        jac[i, Nu - 1] = -s
    for a in range(Nu):
        for b in range(Nu):
            jac[n + a, b] = sqrt_rho * (1.0 if a == b else (-1.0 if b == a - 1 else 0.0))


def _predict(v, y_start, Z_past, C_past, Ay, Au, ly, lu, w, nk, K, logistic, S_tank, tb, tc,
             At, lt, bias, N2):
    u_full = np.empty(N2)
    for i in range(N2):
        u_full[i] = v[min(i, v.size - 1)]
    yhat, dy = _recursion(y_start, Z_past, C_past, u_full, Ay, Au, ly, lu, w, nk, K,
                          logistic, S_tank, tb, tc, At, lt)
    if bias != 0.0:
        for i in range(N2):
            yhat[i] += bias
    return yhat, dy


def _gauss_newton_loops(y_start, Z_past, C_past, Ay, Au, ly, lu, w, nk, K, logistic,
                        S_tank, tb, tc, At, lt, bias, N1, sqrt_rho, r_track, u_prev, v0, lb, ub,
                        max_iter, tol):
    """``(v, code, nit, yhat, dyhat_du)``; `code` indexes :data:`STATUS_MESSAGES`."""
    n = v0.size
    N2 = Z_past.shape[0]
    m = r_track.size + n
    v = v0.copy()
    yhat, dy = _predict(v, y_start, Z_past, C_past, Ay, Au, ly, lu, w, nk, K, logistic,
                        S_tank, tb, tc, At, lt, bias, N2)
    e = np.empty(m)
    _residuals(yhat, v, r_track, u_prev, N1, sqrt_rho, e)
    J = 0.0
    for i in range(m):
        J += e[i] * e[i]
    lam = 1e-3
    jac = np.empty((m, n))
    _jacobian(dy, n, N1, sqrt_rho, jac)
    H = np.empty((n, n))
    Hd = np.empty((n, n))
    g = np.empty(n)
    lo = np.empty(n)
    hi = np.empty(n)
    zeros = np.zeros(n)
    v_new = np.empty(n)
    step = np.empty(n)
    e_new = np.empty(m)
    for it in range(1, max_iter + 1):
        for a in range(n):
            for b in range(n):
                s = 0.0
                for i in range(m):
                    s += jac[i, a] * jac[i, b]
                H[a, b] = s
            s = 0.0
            for i in range(m):
                s += jac[i, a] * e[i]
            g[a] = s
            lo[a] = lb[a] - v[a]
            hi[a] = ub[a] - v[a]
        trace = 0.0
        for a in range(n):
            trace += H[a, a]
        scale = trace / n + 1e-12
        while True:
            damp = lam * scale
            for a in range(n):
                for b in range(n):
                    Hd[a, b] = H[a, b] + (damp if a == b else 0.0)
            qp = _box_qp_loops(Hd, g, lo, hi, zeros, 50)
            for a in range(n):
                v_new[a] = min(max(v[a] + qp[a], lb[a]), ub[a])
                step[a] = v_new[a] - v[a]
            yhat_new, dy_new = _predict(v_new, y_start, Z_past, C_past, Ay, Au, ly, lu, w,
                                        nk, K, logistic, S_tank, tb, tc, At, lt, bias, N2)
            _residuals(yhat_new, v_new, r_track, u_prev, N1, sqrt_rho, e_new)
            J_new = 0.0
            for i in range(m):
                J_new += e_new[i] * e_new[i]
            if J_new <= J or lam > 1e8:
                break
            lam *= 10.0
        if J_new > J:
            return v, 1, it, yhat, dy
        # gain ratio: actual over predicted decrease of the Gauss-Newton model
        gs = 0.0
        for a in range(n):
            gs += g[a] * step[a]
        sHs = 0.0
        for b in range(n):
            s = 0.0
            for a in range(n):
                s += step[a] * H[a, b]
            sHs += s * step[b]
        predicted = -(2.0 * gs + sHs)
        ratio = (J - J_new) / predicted if predicted > 0 else 0.0
        if ratio > 0.75:
            lam = max(lam / 3.0, 1e-9)
        elif ratio < 0.25:
            lam *= 2.0
        J_old = J
        v[:] = v_new
        e[:] = e_new
        J, yhat, dy = J_new, yhat_new, dy_new
        # first-order optimality on the box: the projected gradient step vanishes
        _jacobian(dy, n, N1, sqrt_rho, jac)
        max_step = 0.0
        max_proj = 0.0
        for a in range(n):
            s = 0.0
            for i in range(m):
                s += jac[i, a] * e[i]
            proj = min(max(v[a] - 2.0 * s, lb[a]), ub[a]) - v[a]
            max_step = max(max_step, abs(step[a]))
            max_proj = max(max_proj, abs(proj))
        if (max_step <= tol or max_proj <= tol * (1.0 + J)
                or J_old - J <= tol ** 2 * max(1.0, J_old)):
            return v, 0, it, yhat, dy
    return v, 2, max_iter, yhat, dy


@functools.cache
def gauss_newton_kernel():
    """The compiled solve, or None without numba; compiled (or loaded from numba's cache)
    and run once on a tiny problem here, so that no controller step pays for it.

    Returns
    -------
    callable or None
        ``kernel(y_start, Z_past, C_past, Ay, Au, ly, lu, v, nk, K, logistic, S_tank, tb,
        tc, At, lt, bias, N1, sqrt_rho, r_track, u_prev, v0, lb, ub, max_iter, tol)
        -> (plan, code, nit, yhat, dyhat_du)`` (the leading arguments are
        :meth:`cstrctl.narx.HorizonContext.kernel_arguments`).
    """
    predict = compiled(_predict, _recursion=_recursion)
    if predict is None:
        return None
    kernel = compiled(_gauss_newton_loops, _box_qp_loops=_box_qp_loops, _predict=predict,
                      _residuals=_residuals, _jacobian=_jacobian)
    # the argument types of NNMPC's calls: float arrays (C order), ints, a bool, floats
    one, row = np.ones(1), np.ones((1, 1))
    no_tank, none = np.zeros((1, 0)), np.zeros(0)
    kernel(one, row, one, row, row, one, one, one, 0, 1, False, no_tank, none, none,
           np.zeros((0, 1)), none, 0.0, 1, 1.0, one, 0.0, one, -one, one, 1, 1e-6)
    return kernel
