"""The per-plan recursion of :meth:`HorizonContext.predict` compiled by numba, when numba is
installed (the optional ``fast`` extra); without it the numpy recursion of
:mod:`cstrctl.narx._horizon` runs.

Why a compiled kernel: a plan's prediction is a recursion over ``N`` samples with vectors
of ``n_hidden`` entries (7 x 7 for the control model), so numpy spends its time in call
overhead (some 60 calls on tiny arrays) rather than arithmetic: about 55 us per plan in
numpy against 5 us compiled, call included, and an NNMPC step predicts two to four plans
(the step times: ``benchmarks/bench_nnmpc_speed.py``). The compiled code is bit-identical to
this source run by Python, and equals the numpy path to round-off (tests/test_kernels.py).

The tank filters' past part (:func:`_tank_windows`, :func:`_tank_advance`; carried from
call to call by :class:`cstrctl.narx._horizon.TankWindows`) is compiled for the same
reason and because its windows are long (3000 inputs for ``TANK_PARAMS``): the compiled
loops advance many windows together, so their square roots run side by side; they equal
their numpy twins bit for bit (tests/test_tank_windows.py).
"""

from __future__ import annotations

import math

import numpy as np

from cstrctl._compiled import compiled

__all__ = ["horizon_kernel", "tank_advance_kernel", "tank_windows_kernel"]


def _tank_windows(u_ext, a, b, L, tb, tc):
    """Tank contents of the windows that start at ``u_ext[a], ..., u_ext[b-1]`` (loops).

    Window ``j`` holds ``u_ext[j : min(p, j + L)]`` (``p = u_ext.size``, oldest first):
    each tank starts at the steady state ``((u_ext[j] + c) / b)**2`` of its oldest input
    and takes :func:`cstrctl.narx._embedding.tank_step` per input. The windows advance
    together, one input at a time, so that their independent recursions run side by side
    (the inner loop, over a contiguous slice of the open windows, is vectorised) instead
    of one after the other, each waiting for its square roots. Window ``1 + i`` of the
    last ``nk + L`` past inputs is row ``i``'s past part of a horizon.

    Returns
    -------
    ndarray, shape (b - a, n_tanks)
    """
    p = u_ext.size
    nt = tb.size
    n = b - a
    Z = np.empty((nt, n))
    for t in range(nt):
        b_t = tb[t]
        for j in range(n):
            Z[t, j] = ((u_ext[a + j] + tc[t]) / b_t) ** 2
        for idx in range(a, p):
            # the windows open at idx: started by then and not yet past their L inputs
            open_ = Z[t, max(a, idx - L + 1) - a:min(b, idx + 1) - a]
            u = u_ext[idx] + tc[t]
            for j in range(open_.size):
                z = open_[j]
                open_[j] = z + (u - b_t * math.sqrt(max(z, 0.0)))
    S = np.empty((n, nt))
    for t in range(nt):
        for j in range(n):
            S[j, t] = Z[t, j]
    return S


def _tank_advance(contents, u_new, first_open, tb, tc):
    """Tank windows one sample later (loops): window ``j`` is window ``j + 1`` of
    `contents` (row ``r`` holds window ``r + 1``), with `u_new` added from row
    `first_open` on (:func:`cstrctl.narx._embedding.tank_step`; the rows before it held
    their whole window already).

    Returns
    -------
    ndarray, shape (n - 1, n_tanks)
    """
    n, nt = contents.shape
    out = np.empty((max(n - 1, 0), nt))
    for r in range(n - 1):
        for t in range(nt):
            z = contents[r + 1, t]
            if r >= first_open:
                z = z + ((u_new + tc[t]) - tb[t] * math.sqrt(max(z, 0.0)))
            out[r, t] = z
    return out


def _recursion(y_start, Z_past, C_past, u_future, Ay, Au, ly, lu, v, nk, K, logistic,
               S_tank, tb, tc, At, lt):
    """Predictions and their Jacobian (plain loops: the source numba compiles)."""
    na = y_start.size
    N = u_future.size
    n_hidden = v.size
    nt = tb.size
    ybuf = np.empty(na + N)
    ybuf[:na] = y_start
    D = np.zeros((na + N, N))
    ylags = np.empty(na)
    z = np.empty(n_hidden)
    vd = np.empty(n_hidden)
    q = np.empty(nt)
    dq = np.zeros((nt, N))  # d q / d u_future of the row's tank outflows
    for i in range(N):
        # the tanks of row i: its past contents, then its planned inputs u_future[:i-nk+1]
        for t in range(nt):
            zt = S_tank[i, t]
            for j in range(N):
                dq[t, j] = 0.0
            for j in range(i - nk + 1):
                g = 1.0 - tb[t] / (2.0 * math.sqrt(zt)) if zt > 0.0 else 1.0
                for m in range(j):
                    dq[t, m] *= g
                dq[t, j] = 1.0
                zt = zt + ((u_future[j] + tc[t]) - tb[t] * math.sqrt(max(zt, 0.0)))
            r = math.sqrt(max(zt, 0.0))
            q[t] = tb[t] * r - tc[t]
            dr = tb[t] / (2.0 * r) if zt > 0.0 else 0.0
            for j in range(N):
                dq[t, j] *= dr
        for m in range(na):
            ylags[m] = ybuf[na + i - 1 - m]
        # the planned inputs' lags of row i: u_future[i - nk - l], l < K
        cu = 0.0
        for l in range(K):
            j = i - nk - l
            if j >= 0:
                cu += u_future[j] * lu[l]
        for t in range(nt):
            cu += q[t] * lt[t]
        yl = 0.0
        for m in range(na):
            yl += ylags[m] * ly[m]
        hv = 0.0
        for h in range(n_hidden):
            s = 0.0
            for l in range(K):
                j = i - nk - l
                if j >= 0:
                    s += u_future[j] * Au[l, h]
            for t in range(nt):
                s += q[t] * At[t, h]
            zy = 0.0
            for m in range(na):
                zy += ylags[m] * Ay[m, h]
            z[h] = zy + (Z_past[i, h] + s)
        for h in range(n_hidden):
            if logistic:
                hid = 0.5 * (1.0 + math.tanh(0.5 * z[h]))
                vd[h] = hid * (1.0 - hid) * v[h]
            else:
                hid = math.tanh(z[h])
                vd[h] = (1.0 - hid * hid) * v[h]
            hv += hid * v[h]
        ybuf[na + i] = ((C_past[i] + cu) + yl) + hv
        # d f_i / d y-lags through the earlier predictions, then the direct input terms
        for m in range(na):
            gy = 0.0
            for h in range(n_hidden):
                gy += vd[h] * Ay[m, h]
            gy += ly[m]
            row = na + i - 1 - m
            for j in range(N):
                D[na + i, j] += gy * D[row, j]
        for l in range(K):
            j = i - nk - l
            if j >= 0:
                gu = 0.0
                for h in range(n_hidden):
                    gu += vd[h] * Au[l, h]
                gu += lu[l]
                D[na + i, j] += gu
        for t in range(nt):
            gq = 0.0
            for h in range(n_hidden):
                gq += vd[h] * At[t, h]
            gq += lt[t]
            for j in range(N):
                D[na + i, j] += gq * dq[t, j]
    return ybuf[na:].copy(), D[na:].copy()


def horizon_kernel():
    """The compiled recursion, or None without numba.

    Returns
    -------
    callable or None
        ``kernel(y_start, Z_past, C_past, u_future, Ay, Au, ly, lu, v, nk, K, logistic,
        S_tank, tb, tc, At, lt) -> (yhat, dyhat_du)``.
    """
    return compiled(_recursion)


def tank_windows_kernel():
    """The compiled tank windows of :func:`_tank_windows`, or None without numba.

    Returns
    -------
    callable or None
        ``kernel(u_ext, a, b, L, tb, tc) -> S`` (b - a, n_tanks).
    """
    return compiled(_tank_windows)


def tank_advance_kernel():
    """The compiled :func:`_tank_advance`, or None without numba.

    Returns
    -------
    callable or None
        ``kernel(contents, u_new, first_open, tb, tc) -> contents one sample later``.
    """
    return compiled(_tank_advance)
