"""Classical Runge-Kutta of the plant equations for the controllers that predict with them.

The ideal NMPC predicts with :func:`rk4_horizon` (the concentrations over a horizon and
their exact derivative); the peak guard of the ideal NMPC and the linear MPC runs the
nominal plant beside the loop with :func:`rk4_sample`. Both are plain loops over floats,
compiled by numba when it is installed (:func:`cstrctl._compiled.compiled`; the same
source run by Python otherwise): on two states numpy spends its time in call overhead,
and the ideal NMPC predicts 2 to 4 plans a step (about 0.6 ms each in Python, a few
microseconds compiled). The compiled code computes the same sums in the same order as the
Python source and agrees with it to round-off (tests/test_kernels.py).
"""

from __future__ import annotations

import math

import numpy as np

from cstrctl._compiled import compiled
from cstrctl.plant import OUTFLOW_COEFF

__all__ = ["rk4_horizon", "rk4_sample"]


def _rhs(h, c, w, Cb1, Cb2, k1, k2, w2, h_min, outflow):
    """The plant's ``(dh/dt, dCb/dt)`` at ``(h, c)`` with the input ``w`` (floats)."""
    hh = h if h > h_min else h_min
    # ** 2, not a product: the same rounding as the plant's numpy right-hand side
    return (w + w2 - outflow * math.sqrt(hh),
            ((Cb1 - c) * w + (Cb2 - c) * w2) / hh - k1 * c / (1 + k2 * c) ** 2)


def _rk4_sample_loops(h, c, w, dt, substeps, Cb1, Cb2, k1, k2, w2, h_min, outflow):
    """The state ``(h, Cb)`` one sample `dt` on, ``substeps`` RK4 steps (floats)."""
    step = dt / substeps
    half = 0.5 * step
    sixth = step / 6.0
    for _ in range(substeps):
        f1h, f1c = _rhs(h, c, w, Cb1, Cb2, k1, k2, w2, h_min, outflow)
        f2h, f2c = _rhs(h + half * f1h, c + half * f1c, w, Cb1, Cb2, k1, k2, w2, h_min, outflow)
        f3h, f3c = _rhs(h + half * f2h, c + half * f2c, w, Cb1, Cb2, k1, k2, w2, h_min, outflow)
        f4h, f4c = _rhs(h + step * f3h, c + step * f3c, w, Cb1, Cb2, k1, k2, w2, h_min, outflow)
        h = h + sixth * (f1h + 2.0 * f2h + 2.0 * f3h + f4h)
        c = c + sixth * (f1c + 2.0 * f2c + 2.0 * f3c + f4c)
    return h, c


def _stage(h, c, w, q0, q1, q2, q3, q4, q5, Cb1, Cb2, k1, k2, w2, h_min, outflow):
    """One RK4 stage: the rhs at ``(h, c)`` and the tangent's derivative ``J q + [0 | B]``.

    The tangent ``q = (dh/dh0, dh/dc0, dh/du, dc/dh0, dc/dc0, dc/du)``; returns
    ``(dh, dc, dq0, ..., dq5)``.
    """
    active = h > h_min
    hh = h if active else h_min
    rh = math.sqrt(hh)
    den = 1.0 + k2 * c
    inflow = (Cb1 - c) * w + (Cb2 - c) * w2
    dh = w + w2 - outflow * rh
    dc = inflow / hh - k1 * c / (den * den)
    a00 = -0.5 * outflow / rh if active else 0.0
    a10 = -inflow / (hh * hh) if active else 0.0
    a11 = -(w + w2) / hh - k1 * (1.0 - k2 * c) / (den * den * den)
    b1 = (Cb1 - c) / hh
    return (dh, dc, a00 * q0, a00 * q1, a00 * q2 + 1.0, a10 * q0 + a11 * q3,
            a10 * q1 + a11 * q4, a10 * q2 + a11 * q5 + b1)


def _rk4_horizon_loops(h, c, u, dt, substeps, Cb1, Cb2, k1, k2, w2, h_min, outflow, y, dy):
    """Fill ``y[m] = Cb(k+1+m)`` and ``dy[m, j] = d y[m] / d u[j]`` (floats and arrays).

    The derivative is that of the discrete RK4 map: the variational equations integrated
    with the same stages; per sample the tangent ``[dx/dx0 | dx/du]`` starts from the
    identity, then the samples' Jacobians are chained.
    """
    n = u.size
    step = dt / substeps
    s = 0.5 * step
    w6 = step / 6.0
    A = np.empty((n, 4))  # per sample dF/dx, row-major
    B = np.empty((n, 2))  # per sample dF/du
    for m in range(n):
        w = float(u[m])
        p00, p01, g0, p10, p11, g1 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0
        for _ in range(substeps):
            f1h, f1c, a0, a1, a2, a3, a4, a5 = _stage(
                h, c, w, p00, p01, g0, p10, p11, g1, Cb1, Cb2, k1, k2, w2, h_min, outflow)
            f2h, f2c, b0, b1, b2, b3, b4, b5 = _stage(
                h + s * f1h, c + s * f1c, w, p00 + s * a0, p01 + s * a1, g0 + s * a2,
                p10 + s * a3, p11 + s * a4, g1 + s * a5, Cb1, Cb2, k1, k2, w2, h_min, outflow)
            f3h, f3c, c0, c1, c2, c3, c4, c5 = _stage(
                h + s * f2h, c + s * f2c, w, p00 + s * b0, p01 + s * b1, g0 + s * b2,
                p10 + s * b3, p11 + s * b4, g1 + s * b5, Cb1, Cb2, k1, k2, w2, h_min, outflow)
            f4h, f4c, d0, d1, d2, d3, d4, d5 = _stage(
                h + step * f3h, c + step * f3c, w, p00 + step * c0, p01 + step * c1,
                g0 + step * c2, p10 + step * c3, p11 + step * c4, g1 + step * c5,
                Cb1, Cb2, k1, k2, w2, h_min, outflow)
            h = h + w6 * (f1h + 2.0 * f2h + 2.0 * f3h + f4h)
            c = c + w6 * (f1c + 2.0 * f2c + 2.0 * f3c + f4c)
            p00 += w6 * (a0 + 2.0 * b0 + 2.0 * c0 + d0)
            p01 += w6 * (a1 + 2.0 * b1 + 2.0 * c1 + d1)
            g0 += w6 * (a2 + 2.0 * b2 + 2.0 * c2 + d2)
            p10 += w6 * (a3 + 2.0 * b3 + 2.0 * c3 + d3)
            p11 += w6 * (a4 + 2.0 * b4 + 2.0 * c4 + d4)
            g1 += w6 * (a5 + 2.0 * b5 + 2.0 * c5 + d5)
        y[m] = c
        A[m, 0], A[m, 1], A[m, 2], A[m, 3] = p00, p01, p10, p11
        B[m, 0], B[m, 1] = g0, g1
    for j in range(n):
        s0, s1 = B[j, 0], B[j, 1]
        dy[j, j] = s1
        for m in range(j + 1, n):
            s0, s1 = A[m, 0] * s0 + A[m, 1] * s1, A[m, 2] * s0 + A[m, 3] * s1
            dy[m, j] = s1


def _constants(plant):
    """The plant's parameters as the kernels take them (passed, not read as globals: numba
    would freeze a global into its cached machine code)."""
    p = plant.params
    return p.Cb1, p.Cb2, p.k1, p.k2, p.w2, p.h_min, OUTFLOW_COEFF


def rk4_horizon(plant, x0, u, dt, substeps):
    """Predict ``Cb`` over a horizon with RK4 and its exact derivative.

    The derivative is that of the discrete RK4 map itself (the variational equations
    integrated with the same stages), so gradients are exact for the discretised model.

    Parameters
    ----------
    plant : CSTR
        The plant whose equations are integrated.
    x0 : array_like, shape (2,)
        State ``[h, Cb]`` now.
    u : array_like, shape (N,)
        Inputs ``u(k), ..., u(k+N-1)``, each held one sample.
    dt : float
        Sample time (s).
    substeps : int
        RK4 steps per sample.

    Returns
    -------
    y : ndarray, shape (N,)
        ``Cb(k+1), ..., Cb(k+N)``.
    dy_du : ndarray, shape (N, N)
        ``d y[i] / d u[j]``, lower triangular.
    """
    u = np.ascontiguousarray(u, dtype=float).ravel()
    y = np.empty(u.size)
    dy = np.zeros((u.size, u.size))
    _horizon_kernel()(float(x0[0]), float(x0[1]), u, float(dt), int(substeps),
                      *_constants(plant), y, dy)
    return y, dy


def rk4_sample(plant, x, w, dt, substeps):
    """The plant's state one sample on from `x` with the input `w` held, by RK4.

    Parameters
    ----------
    plant : CSTR
        The plant whose equations are integrated.
    x : array_like, shape (2,)
        State ``[h, Cb]`` now.
    w : float
        Feed flow ``w1`` (l/s) held over the sample.
    dt : float
        Sample time (s).
    substeps : int
        RK4 steps per sample.

    Returns
    -------
    ndarray, shape (2,)
    """
    h, c = _sample_kernel()(float(x[0]), float(x[1]), float(w), float(dt), int(substeps),
                            *_constants(plant))
    return np.array([h, c])


def _horizon_kernel():
    """:func:`_rk4_horizon_loops` compiled, or the Python function without numba."""
    return compiled(_rk4_horizon_loops, _stage=_stage) or _rk4_horizon_loops


def _sample_kernel():
    """:func:`_rk4_sample_loops` compiled, or the Python function without numba."""
    return compiled(_rk4_sample_loops, _rhs=_rhs) or _rk4_sample_loops
