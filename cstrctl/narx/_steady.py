"""A NARX model's own steady states: the fixed points it comes to rest at on held inputs.

Used by the controllers (the peak guard's map, the estimators' start at rest) and by the
validation (the model's steady states against the plant's).
"""

from __future__ import annotations

import numpy as np

__all__ = ["fixed_point", "model_steady_state_map", "one_step"]


def one_step(model, y_past, u):
    """The model's next output from the outputs `y_past` (most recent last), `u` held.

    Parameters
    ----------
    model : NARXModel or compatible
        A model with ``predict_horizon(y_past, u_past, u_future)`` and the lags of the
        NNMPC contract.
    y_past : array_like, shape (n_output_lags,)
        Past outputs, most recent last.
    u : float
        The input, held over the whole input history and the coming sample.

    Returns
    -------
    float
    """
    nh = int(getattr(model, "n_input_history_", model.n_input_lags + model.input_delay))
    yhat, _ = model.predict_horizon(np.asarray(y_past, dtype=float), np.full(nh, u),
                                    np.array([u]))
    return float(yhat[0])


def fixed_point(model, u, y, *, stable_only=False, rel_step=1e-4, max_iter=60, tol=1e-9):
    """Newton on ``g(y) = f(y, ..., y; u) - y`` from `y`, the slope by a forward difference.

    Parameters
    ----------
    model : NARXModel or compatible
        As :func:`one_step`.
    u : float
        The held input.
    y : float
        The start.
    stable_only : bool, default=False
        Give up where the slope of ``g`` is not negative (a quick screen for an unstable
        fixed point of a one-output-lag model; the check of the steady states tests the
        converged point's stability instead).
    rel_step : float, default=1e-4
        Difference step, relative to ``max(1, |y|)``.
    max_iter : int, default=60
        Newton iterations (steps are clipped to +-2).
    tol : float, default=1e-9
        Stop when the step is below `tol`.

    Returns
    -------
    float
        The fixed point; NaN if Newton did not converge (or gave up).
    """
    na = int(model.n_output_lags)
    for _ in range(max_iter):
        g = one_step(model, np.full(na, y), u) - y
        h = rel_step * max(1.0, abs(y))
        slope = (one_step(model, np.full(na, y + h), u) - (y + h) - g) / h
        if not np.isfinite(slope) or (slope >= 0.0 if stable_only else slope == 0.0):
            return float("nan")
        step = float(np.clip(-g / slope, -2.0, 2.0))
        y += step
        if abs(step) < tol:
            return y
    return float("nan")


def model_steady_state_map(model, u_grid, y_start, *, max_iter=60, tol=1e-9):
    """Steady states of a NARX model on a grid of constant inputs (Newton on ``f(y, u) = y``).

    Parameters
    ----------
    model : NARXModel or compatible
        A model with ``predict_horizon(y_past, u_past, u_future)`` and the lags of the
        NNMPC contract.
    u_grid : ndarray, shape (n,)
        Constant inputs, increasing; each solve starts from the last one's steady state
        (continuation along the map).
    y_start : float
        Output the first solve starts from.
    max_iter : int, default=60
        Newton iterations per input.
    tol : float, default=1e-9
        Stop when the step is below `tol`.

    Returns
    -------
    ndarray, shape (n,)
        The steady-state outputs (NaN where Newton did not converge).
    """
    out = np.full(len(u_grid), np.nan)
    y = float(y_start)
    for i, u in enumerate(np.asarray(u_grid, dtype=float)):
        out[i] = fixed_point(model, u, y, stable_only=True, max_iter=max_iter, tol=tol)
        # the next solve starts here, or where the last one converged, or at y_start
        y = out[i] if np.isfinite(out[i]) else (
            out[i - 1] if i and np.isfinite(out[i - 1]) else float(y_start))
    return out
