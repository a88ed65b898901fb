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

__all__ = ["block_lengths", "block_matrix", "input_features", "rollout"]


def block_lengths(input_blocks):
    """Lengths of the blocks, most recent first, from ``(nB, L)`` or ``((n1, L1), ...)``."""
    if not input_blocks:
        return ()
    if isinstance(input_blocks[0], int | np.integer):
        input_blocks = (input_blocks,)
    return tuple(int(length) for n, length in input_blocks for _ in range(int(n)))


def input_features(u, n_input_lags, input_delay, input_blocks=None):
    """Input regressors of every target index ``t`` (NaN where they do not exist).

    Columns ``i < nb``: ``u[t - 1 - input_delay - i]``. With ``input_blocks``, one more
    column per block (``(nB, L)``: ``nB`` blocks of ``L`` samples; or groups
    ``((n1, L1), (n2, L2), ...)``, most recent first): the mean of ``u`` over the
    block, the blocks laid back to back before the dense lags (the first ends at
    ``u[s - 1]``, ``s = t - input_delay - nb``), from a cumulative sum (no ``nB L``
    columns formed).

    Returns
    -------
    ndarray, shape (n, nb + n_blocks)
    """
    n = u.size
    lengths = block_lengths(input_blocks)
    U = np.full((n, n_input_lags + len(lengths)), np.nan)
    for i in range(n_input_lags):
        shift = 1 + input_delay + i
        if shift < n:
            U[shift:, i] = u[:n - shift]
    if lengths:
        csum = np.concatenate([[0.0], np.cumsum(u)])
        offset = input_delay + n_input_lags  # s = t - offset
        back = 0  # samples between s and the block's end
        for j, length in enumerate(lengths):
            first = offset + back + length  # smallest t whose block exists
            if first < n:
                s = np.arange(first, n) - offset
                U[first:, n_input_lags + j] = (csum[s - back]
                                               - csum[s - back - length]) / length
            back += length
    return U


def block_matrix(n_input_lags, input_blocks):
    """``T`` with ``features = raw_lags @ T``, raw lag ``l`` = ``u[t - 1 - nk - l]``.

    Shape ``(nb + sum(lengths), nb + n_blocks)``: the identity on the dense lags,
    ``1/L`` on each block's samples.
    """
    lengths = block_lengths(input_blocks)
    nb = n_input_lags
    T = np.zeros((nb + sum(lengths), nb + len(lengths)))
    T[:nb, :nb] = np.eye(nb)
    row = nb
    for j, length in enumerate(lengths):
        T[row:row + length, nb + j] = 1.0 / length
        row += length
    return T


def rollout(net, y, U, starts, horizon, n_output_lags, sensitivities=False):
    """Predict ``horizon`` steps ahead from each start, optionally with d/dtheta.

    Parameters
    ----------
    net : cstrctl._narx_net.Net
    y : ndarray, shape (n,)
        Measured outputs (only ``y[s - na : s]`` of each window is read).
    U : ndarray, shape (n, nb)
        :func:`input_features` of the input record.
    starts : ndarray of int, shape (W,)
        First predicted index of each window (``>= max_lag``, ``+ horizon <= n``).
    horizon : int
    n_output_lags : int
    sensitivities : bool

    Returns
    -------
    pred : ndarray, shape (W, horizon)
    sens : ndarray, shape (W, horizon, n_params) or None
    """
    na = n_output_lags
    W = starts.size
    B = np.empty((W, na + horizon))
    B[:, :na] = y[starts[:, None] - na + np.arange(na)]
    S = None
    if sensitivities:
        S = np.zeros((W, na + horizon, net.theta.size))
    for j in range(horizon):
        X = np.concatenate([B[:, j:na + j][:, ::-1], U[starts + j]], axis=1)
        if sensitivities:
            f, dfdx, dfdt = net.predict_with_derivatives(X)
            s = dfdt
            for lag in range(1, na + 1):
                if j - lag >= 0:  # the lagged output is a prediction, not a measurement
                    s += dfdx[:, lag - 1, None] * S[:, na + j - lag]
            S[:, na + j] = s
        else:
            f = net.predict(X)
        B[:, na + j] = f
    return B[:, na:], (S[:, na:] if sensitivities else None)
