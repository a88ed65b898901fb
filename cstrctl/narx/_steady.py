"""A NARX model's own steady states: the fixed points it comes to rest at on held inputs.

Used by the controllers (the peak guard's map, the estimators' start at rest) and by the
validation (the model's steady states against the plant's).
"""

from __future__ import annotations

import numpy as np

__all__ = ["model_steady_state_map"]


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
    na = int(model.n_output_lags)
    nh = int(getattr(model, "n_input_history_", model.n_input_lags + model.input_delay))
    step_u = np.ones(1)

    def residual(y, u):
        yhat, _ = model.predict_horizon(np.full(na, y), np.full(nh, u), u * step_u)
        return float(yhat[0]) - y

    out = np.full(len(u_grid), np.nan)
    y = float(y_start)
    for i, u in enumerate(np.asarray(u_grid, dtype=float)):
        for _ in range(max_iter):
            g = residual(y, u)
            h = 1e-4 * max(1.0, abs(y))
            slope = (residual(y + h, u) - g) / h
            if not np.isfinite(slope) or slope >= 0.0:   # not a stable fixed point
                break
            dy = -g / slope
            y += float(np.clip(dy, -2.0, 2.0))
            if abs(dy) < tol:
                out[i] = y
                break
        if not np.isfinite(out[i]):
            y = out[i - 1] if i and np.isfinite(out[i - 1]) else float(y_start)
    return out
