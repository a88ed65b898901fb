"""Private recursive (multi-step) prediction with forward sensitivities.

A batch of ``W`` windows is rolled out in parallel, each from measured initial outputs:
window ``w`` starts at target index ``s = starts[w]`` and predicts ``y[s], ..., y[s+H-1]``
feeding its own predictions back into the output lags. With sensitivities, the
derivative of every prediction with respect to the parameters is propagated through
the recursion (forward sensitivity / real-time recurrent learning)::

    S[t] = df/dtheta + sum_l df/dy(t-l) * S[t-l]      (S = 0 for measured outputs)
"""

from __future__ import annotations

import numpy as np

__all__ = ["rollout"]


def rollout(net, y, U, starts, horizon, n_output_lags, sensitivities=False, out=None):
    """Predict ``horizon`` steps ahead from each start, optionally with d/dtheta.

    Parameters
    ----------
    net : cstrctl.narx._net.Net
        The network with its scalers and structure.
    y : ndarray, shape (n,)
        Measured outputs (only ``y[s - na : s]`` of each window is read).
    U : ndarray, shape (n, nb)
        :func:`cstrctl.narx._embedding.input_features` of the input record.
    starts : ndarray of int, shape (W,)
        First predicted index of each window (``>= max_lag``, ``+ horizon <= n``).
    horizon : int
        Steps predicted from each start.
    n_output_lags : int
        ``na``.
    sensitivities : bool
        Also propagate ``d pred / d theta``.
    out : ndarray, shape (W, horizon, n_params), optional
        Where to write the sensitivities (a new array by default).

    Returns
    -------
    pred : ndarray, shape (W, horizon)
    sens : ndarray, shape (W, horizon, n_params) or None
        C-contiguous (``sens.reshape(W * horizon, -1)`` is a view).
    """
    na = n_output_lags
    W = starts.size
    B = np.empty((W, na + horizon))
    B[:, :na] = y[starts[:, None] - na + np.arange(na)]
    S = None
    if sensitivities:  # only the predictions' (a measured output's is zero), contiguous
        S = np.empty((W, horizon, net.theta.size)) if out is None else out
    for j in range(horizon):
        X = np.concatenate([B[:, j:na + j][:, ::-1], U[starts + j]], axis=1)
        if sensitivities:
            s = S[:, j]
            f, dfdx, _ = net.predict_with_derivatives(X, out=s)
            for lag in range(1, na + 1):
                if j - lag >= 0:  # the lagged output is a prediction, not a measurement
                    s += dfdx[:, lag - 1, None] * S[:, j - lag]
        else:
            f = net.predict(X)
        B[:, na + j] = f
    return B[:, na:], S
