"""The per-plan recursion of :meth:`HorizonContext.predict` compiled by numba, when numba is
installed (the optional ``fast`` extra); without it the numpy recursion of
:mod:`cstrctl.narx._horizon` runs.

Why a compiled kernel: a plan's prediction is a recursion over ``N`` samples with vectors
of ``n_hidden`` entries (7 x 7 for the control model), so numpy spends its time in call
overhead (some 60 calls on tiny arrays) rather than arithmetic: about 55 us per plan in
numpy against 5 us compiled, call included, and an NNMPC step predicts two to four plans
(the step times: ``benchmarks/bench_nnmpc_speed.py``). The compiled code is bit-identical to
this source run by Python, and equals the numpy path to round-off (tests/test_kernels.py).
"""

from __future__ import annotations

import math

import numpy as np

from cstrctl._compiled import compiled

__all__ = ["horizon_kernel", "tank_past_kernel"]


def _tank_past(u_ext, p, nk, L, N, tb, tc):
    """Tank contents of each horizon row after its window's past inputs (plain loops).

    Row ``i``'s window holds raw lags ``l = L-1, ..., 0`` (oldest first) of
    ``u_ext[p - nk + i - l]``; the entries with index ``>= p`` are planned inputs, left
    to the recursion. Each tank starts at the steady state of the oldest input and
    takes :func:`cstrctl.narx._embedding.tank_step` per past input.
    """
    nt = tb.size
    S = np.empty((N, nt))
    for i in range(N):
        first = p - nk + i - (L - 1)  # index of the oldest input
        last = min(p, p - nk + i + 1)  # one past the newest past input
        for t in range(nt):
            z = ((u_ext[first] + tc[t]) / tb[t]) ** 2
            for idx in range(first, last):
                z = z + ((u_ext[idx] + tc[t]) - tb[t] * math.sqrt(max(z, 0.0)))
            S[i, t] = z
    return S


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


def tank_past_kernel():
    """The compiled past part of the tank filters over a horizon, or None without numba.

    Returns
    -------
    callable or None
        ``kernel(u_ext, p, nk, L, N, tb, tc) -> S`` (N, n_tanks), see :func:`_tank_past`.
    """
    return compiled(_tank_past)
