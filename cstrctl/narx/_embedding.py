"""Lag embedding of SISO records: the NARX regressors, their checks, and the input blocks.

Lag convention (fixed, shared with :mod:`cstrctl.validation` and the controllers)::

    y(t+1) = f(y(t), ..., y(t-na+1), u(t-nk), ..., u(t-nk-nb+1))

with ``na = n_output_lags``, ``nb = n_input_lags``, ``nk = input_delay`` (the paper:
2, 2, 0). Data convention: ``y[k] = Cb(k dt)`` and ``u[k]`` is held over
``[k dt, (k+1) dt)``, so ``y[k+1]`` depends on ``u[k]``.

Long input memory in few regressors: ``input_blocks = (nB, L)`` (or groups
``((n1, L1), (n2, L2), ...)``, most recent first) appends the means of ``u`` over
consecutive blocks of ``L`` samples laid back to back before the dense input lags.
:func:`input_features` forms all input regressors of a record, :func:`block_matrix` the
linear map from raw input lags to them (what the controller's Jacobian folds in).

Long input memory as low-pass filters: ``input_filters = (tau_1, ..., tau_m)`` (time
constants in samples) appends ``m`` columns, each a first-order low-pass filter of ``u``
realised as a normalised exponential FIR kernel over the ``filter_length`` most recent
raw input lags (``w_l = a^l (1 - a) / (1 - a^L)``, ``a = exp(-1/tau)``, ``l = 0..L-1``,
lag 0 = ``u[t-1-nk]``): like the block means, a fixed linear map of the raw input
history (:func:`filter_weights`), so the horizon Jacobian, the free run and the
python-control state need nothing else.

Long input memory as tank filters: ``input_tanks = ((tau_1, c_1), ...)`` appends one
column per tank, the outflow of a gravity-drained tank fed by ``u + c`` and run over the
``tank_length`` most recent raw inputs (:func:`tank_features`)::

    z <- z + (u + c) - b sqrt(z),    q = b sqrt(z) - c,    b = sqrt(2 (1 + c) / tau_1)

(``z`` the tank's content in input x samples, started at its steady state for the
window's oldest input). At a steady input ``q = u``; after a step the filter follows
with a time constant ``2 (q + c) / b**2`` samples that grows with its own value
(``tau_1`` at ``q = 1``): the mass balance of the plant's level, ``dh/dt = w1 + w2 -
0.2 sqrt(h)``, whose time constant runs from ~5 s (empty) to ~200 s (``w1 = 4``), which
no fixed linear filter can follow. Not a linear map of the input history: the horizon,
the free run and the python-control state evaluate it from the raw window.
"""

from __future__ import annotations

import itertools
import math
import numbers

import numpy as np

from cstrctl._validate import check_finite_positive, check_int
from cstrctl.data import _check_record, decimate_io

__all__ = ["MAX_LAG", "block_lengths", "block_matrix", "filter_weights", "input_features",
           "lag_embed", "tank_coefficients", "tank_features", "tank_step"]

#: Largest lag order, input delay, block count and block length, and largest input
#: history ``n_input_lags + input_delay + sum of the block lengths`` (samples at the
#: model's sample time). The control model reads 3000 past inputs (its tank window).
MAX_LAG = 10_000


def _max_lag(n_output_lags, n_input_lags, input_delay, input_blocks=None, filters=None,
             tanks=None):
    return max(n_output_lags,
               input_delay + _raw_span(n_input_lags, input_blocks, filters, tanks))


def _block_span(input_blocks):
    return sum(block_lengths(input_blocks))


def _raw_span(n_input_lags, input_blocks=None, filters=None, tanks=None):
    """Raw input lags the regressors read (dense lags and blocks, the filters' kernel, the
    tanks' window)."""
    span = n_input_lags + _block_span(input_blocks)
    if filters:
        span = max(span, filters[1])
    return max(span, tanks[1]) if tanks else span


def _is_sequence(value, length=None):
    """Whether `value` is a sized sequence that is not a string: non-empty, or of exactly
    `length` items."""
    if isinstance(value, str | bytes) or not hasattr(value, "__len__"):
        return False
    return len(value) > 0 if length is None else len(value) == length


def _check_tanks(input_tanks, tank_length=None):
    """``None`` or ``(((tau_1, c), ...), length)`` from tank pairs and a window length.

    ``tank_length`` defaults to ``ceil(8 * max(tau_1))`` (``2 tau`` of a tank filled by
    an input of 4 with ``c = 0.1``: the start from the oldest input's steady state is
    then forgotten to ``exp(-2)`` or better).
    """
    if input_tanks is None:
        return None
    bad = ValueError("`input_tanks` must be None or a non-empty sequence of pairs "
                     f"(tau_1 in samples > 0, c >= 0); got {input_tanks!r}.")
    if not _is_sequence(input_tanks):
        raise bad
    pairs = []
    for pair in input_tanks:
        if not _is_sequence(pair, 2):
            raise bad
        tau = check_finite_positive("input_tanks tau_1", pair[0])
        c = pair[1]
        if isinstance(c, bool) or not isinstance(c, numbers.Real) or not np.isfinite(c) \
                or c < 0:
            raise ValueError(f"`input_tanks` offset c must be a finite number >= 0; got "
                             f"{c!r}.")
        pairs.append((float(tau), float(c)))
    if tank_length is None:
        length = math.ceil(8.0 * max(t for t, _ in pairs))
        if length > MAX_LAG:
            raise ValueError(f"the default `tank_length` = ceil(8 * max(tau_1)) must be at "
                             f"most {MAX_LAG} samples; got {length} (give `tank_length` or "
                             "shorter time constants).")
    else:
        length = check_int("tank_length", tank_length, minimum=2, maximum=MAX_LAG)
    return tuple(pairs), length


def tank_coefficients(tanks):
    """``(b, c)`` of the tank filters: outflow coefficients and offsets, one per tank.

    Parameters
    ----------
    tanks : (tuple of (float, float), int)
        Checked ``(((tau_1, c), ...), window length)``.

    Returns
    -------
    b, c : ndarray, shape (n_tanks,)
        ``b = sqrt(2 (1 + c) / tau_1)``: the time constant ``2 (q + c) / b**2`` is
        ``tau_1`` samples at ``q = 1``.
    """
    pairs = np.asarray(tanks[0], dtype=float).reshape(-1, 2)
    c = pairs[:, 1].copy()
    return np.sqrt(2.0 * (1.0 + c) / pairs[:, 0]), c


def tank_step(z, u, b, c):
    """One sample of the tank filters: ``z + (u + c) - b sqrt(max(z, 0))``.

    The one expression every path (records, horizon, python-control state) evaluates,
    so that they agree to the last bit.

    Parameters
    ----------
    z : float or ndarray
        Contents before the sample.
    u : float or ndarray
        Input of the sample.
    b, c : float or ndarray
        :func:`tank_coefficients`.

    Returns
    -------
    float or ndarray
    """
    return z + ((u + c) - b * np.sqrt(np.maximum(z, 0.0)))


def tank_features(u, tanks, input_delay=0):
    """Tank-filter regressors of every target index ``t`` (NaN where the window is short).

    Column ``j``: the outflow ``q = b sqrt(z) - c`` of tank ``j`` after the ``L``
    raw inputs ``u[t-nk-L], ..., u[t-1-nk]`` (oldest first), started at the steady
    state ``z = ((u[t-nk-L] + c) / b)**2`` of the oldest (see the module docstring).

    Parameters
    ----------
    u : ndarray, shape (n,)
        Input record.
    tanks : (tuple of (float, float), int)
        Checked ``(((tau_1, c), ...), window length L)``.
    input_delay : int, default=0
        ``nk``.

    Returns
    -------
    ndarray, shape (n, n_tanks)
    """
    b, c = tank_coefficients(tanks)
    L = tanks[1]
    n = u.size
    out = np.full((n, b.size), np.nan)
    first = input_delay + L  # smallest t whose window is all data
    if first >= n:
        return out
    t = np.arange(first, n)
    oldest = u[t - input_delay - L]
    z = ((oldest[:, None] + c) / b) ** 2
    for lag in range(L - 1, -1, -1):  # the oldest input first
        z = tank_step(z, u[t - 1 - input_delay - lag][:, None], b, c)
    out[first:] = b * np.sqrt(np.maximum(z, 0.0)) - c
    return out


def _check_filters(input_filters, filter_length=None):
    """``None`` or ``(taus, length)`` from time constants (samples) and a kernel length.

    ``filter_length`` defaults to ``ceil(3 * max(taus))`` (the kernel's tail then holds
    ``exp(-3)`` = 5 % of an untruncated filter's weight, renormalised away).
    """
    if input_filters is None:
        return None  # filter_length is ignored without filters (as the NARXModel says)
    if not _is_sequence(input_filters):
        raise ValueError("`input_filters` must be None or a non-empty sequence of time "
                         f"constants (samples, > 0); got {input_filters!r}.")
    taus = tuple(check_finite_positive("input_filters time constant", t)
                 for t in input_filters)
    if filter_length is None:
        length = math.ceil(3.0 * max(taus))
        if length > MAX_LAG:
            raise ValueError(f"the default `filter_length` = ceil(3 * max(input_filters)) "
                             f"must be at most {MAX_LAG} samples; got {length} (give "
                             "`filter_length` or shorter time constants).")
    else:
        length = check_int("filter_length", filter_length, minimum=1, maximum=MAX_LAG)
    return taus, length


def filter_weights(filters):
    """FIR kernels of the input filters: ``W[l, j]`` weighs raw lag ``l`` in filter ``j``.

    Parameters
    ----------
    filters : (tuple of float, int)
        Checked ``(time constants in samples, kernel length L)``.

    Returns
    -------
    ndarray, shape (L, n_filters)
        ``a^l (1 - a) / (1 - a^L)`` with ``a = exp(-1/tau)``: each column sums to 1.
    """
    taus, length = filters
    a = np.exp(-1.0 / np.asarray(taus, dtype=float))
    lags = np.arange(length)[:, None]
    W = a[None, :] ** lags
    return W / W.sum(axis=0)


def _check_blocks(input_blocks):
    """``None`` or groups ``((n_blocks, block_length), ...)`` of ints >= 1.

    Accepts one pair ``(n_blocks, block_length)`` or a sequence of pairs (most recent
    group first), as tuples or lists (a loaded model's JSON gives lists).
    """
    if input_blocks is None:
        return None
    bad = ValueError("`input_blocks` must be None, a pair (n_blocks, block_length) or a "
                     f"sequence of such pairs; got {input_blocks!r}.")
    if not _is_sequence(input_blocks):
        raise bad
    groups = input_blocks
    if isinstance(groups[0], numbers.Integral):
        groups = (groups,)
    out = []
    for g in groups:
        if not _is_sequence(g, 2):
            raise bad
        out.append((check_int("n_blocks", g[0], minimum=1, maximum=MAX_LAG),
                    check_int("block_length", g[1], minimum=1, maximum=MAX_LAG)))
    return tuple(out)


def _check_lags(n_output_lags, n_input_lags, input_delay):
    na = check_int("n_output_lags", n_output_lags, minimum=1, maximum=MAX_LAG)
    nb = check_int("n_input_lags", n_input_lags, minimum=1, maximum=MAX_LAG)
    nk = check_int("input_delay", input_delay, minimum=0, maximum=MAX_LAG)
    return na, nb, nk


def _check_history(n_input_lags, input_delay, input_blocks, filters=None, tanks=None):
    """Raise unless the past inputs a prediction reads stay within :data:`MAX_LAG`."""
    history = input_delay + _raw_span(n_input_lags, input_blocks, filters, tanks)
    if history > MAX_LAG:
        raise ValueError(
            f"the input history `input_delay` + the largest of (`n_input_lags` + the "
            f"lengths of `input_blocks`), `filter_length` and `tank_length` must be at "
            f"most {MAX_LAG} "
            f"samples (larger values cannot run in reasonable time or memory); got "
            f"{history}.")
    return history


def lag_embed(u, y, *, n_output_lags=2, n_input_lags=2, input_delay=0, input_blocks=None,
              input_filters=None, filter_length=None, input_tanks=None, tank_length=None):
    """The NARX regressor matrix and targets of a record (a pure function).

    Parameters
    ----------
    u, y : array_like, shape (n_samples,) or (n_samples, 1)
        Input and output records, time first, same length.
    n_output_lags, n_input_lags, input_delay : int, default=2, 2, 0
        ``na``, ``nb``, ``nk`` of the lag convention in the module docstring.
    input_blocks : (int, int) or sequence of (int, int), optional
        ``(nB, L)``: append the means of ``u`` over ``nB`` consecutive blocks of ``L``
        samples before the dense input lags: column ``na + nb + j`` holds
        ``mean(u[t-nk-nb-(j+1)L : t-nk-nb-jL])`` (long input memory in few regressors).
        A sequence of such pairs lays the groups back to back, most recent first.
    input_filters : sequence of float, optional
        Time constants (samples) of first-order low-pass filters of ``u``, one column
        each after the block means: ``sum_l w_l u[t-1-nk-l]`` over ``l < filter_length``
        (:func:`filter_weights`).
    filter_length : int, optional
        Length ``L`` of the filters' kernels (samples); default ``ceil(3 max tau)``.
    input_tanks : sequence of (float, float), optional
        Tank filters ``(tau_1, c)`` of ``u``, one column each after the filtered inputs
        (:func:`tank_features`).
    tank_length : int, optional
        Window of the tank filters (samples); default ``ceil(8 max tau_1)``.

    Returns
    -------
    X : ndarray, shape (n_samples - max_lag, na + nb [+ nB] [+ n_filters] [+ n_tanks])
        Row ``i`` (target index ``t = max_lag + i``) holds
        ``[y[t-1], ..., y[t-na], u[t-1-nk], ..., u[t-nk-nb]]`` (then the block means and
        the filtered inputs); ``max_lag = max(na, nk + max(nb + nB L, filter_length))``.
    target : ndarray, shape (n_samples - max_lag,)
        ``y[max_lag:]``.

    Raises
    ------
    TypeError
        If a lag, the delay, a block size or the filter length is not an integer, or a
        time constant not a real number.
    ValueError
        If the lengths differ, a value is not finite, a lag, the delay, a block size,
        the filter length or the input history is outside ``[1, MAX_LAG]`` (``nk``:
        ``[0, MAX_LAG]``), a time constant is not > 0, or the record is not longer than
        ``max_lag``.

    Examples
    --------
    >>> X, t = lag_embed([0., 1., 2., 3.], [10., 11., 12., 13.])
    >>> X
    array([[11., 10.,  1.,  0.],
           [12., 11.,  2.,  1.]])
    >>> t
    array([12., 13.])
    """
    na, nb, nk = _check_lags(n_output_lags, n_input_lags, input_delay)
    blocks = _check_blocks(input_blocks)
    filters = _check_filters(input_filters, filter_length)
    tanks = _check_tanks(input_tanks, tank_length)
    _check_history(nb, nk, blocks, filters, tanks)
    u, y = _check_record(u, y)
    m = _max_lag(na, nb, nk, blocks, filters, tanks)
    if y.size <= m:
        raise ValueError(f"the record must be longer than max_lag = {m} samples for these "
                         f"lags; got n_samples = {y.size}.")
    n = y.size
    cols = [y[m - lag:n - lag] for lag in range(1, na + 1)]
    X = np.column_stack([*cols, input_features(u, nb, nk, blocks, filters, tanks)[m:]])
    return X, y[m:].copy()


def block_lengths(input_blocks):
    """Lengths of the blocks, most recent first, from ``(nB, L)`` or ``((n1, L1), ...)``.

    Parameters
    ----------
    input_blocks : (int, int), sequence of (int, int) or None
        Checked blocks (see :func:`lag_embed`).

    Returns
    -------
    tuple of int
        One length per block (empty without blocks).
    """
    if not input_blocks:
        return ()
    if isinstance(input_blocks[0], int | np.integer):
        input_blocks = (input_blocks,)
    return tuple(int(length) for n, length in input_blocks for _ in range(int(n)))


def input_features(u, n_input_lags, input_delay, input_blocks=None, filters=None,
                   tanks=None):
    """Input regressors of every target index ``t`` (NaN where they do not exist).

    Columns ``i < nb``: ``u[t - 1 - input_delay - i]``. With ``input_blocks``, one more
    column per block (``(nB, L)``: ``nB`` blocks of ``L`` samples; or groups
    ``((n1, L1), (n2, L2), ...)``, most recent first): the mean of ``u`` over the
    block, the blocks laid back to back before the dense lags (the first ends at
    ``u[s - 1]``, ``s = t - input_delay - nb``), from a cumulative sum (no ``nB L``
    columns formed). With ``filters``, one more column per filter:
    ``sum_l W[l, j] u[t-1-input_delay-l]`` (:func:`filter_weights`), a convolution.
    With ``tanks``, one more column per tank filter (:func:`tank_features`).

    Parameters
    ----------
    u : ndarray, shape (n,)
        Input record.
    n_input_lags, input_delay : int
        ``nb`` and ``nk``.
    input_blocks : (int, int) or sequence of (int, int), optional
        Checked blocks (see :func:`lag_embed`).
    filters : (tuple of float, int), optional
        Checked filters ``(time constants, kernel length)`` (``_check_filters``).
    tanks : (tuple of (float, float), int), optional
        Checked tank filters (``_check_tanks``).

    Returns
    -------
    ndarray, shape (n, nb + n_blocks + n_filters + n_tanks)
    """
    n = u.size
    lengths = block_lengths(input_blocks)
    n_filters = len(filters[0]) if filters else 0
    U = np.full((n, n_input_lags + len(lengths) + n_filters), np.nan)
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
    if filters:
        W = filter_weights(filters)
        first = input_delay + W.shape[0]  # smallest t whose kernel is all data
        col = n_input_lags + len(lengths)
        for j in range(n_filters):
            if first < n:
                # conv[i] = sum_l W[l, j] u[i - l]; column t reads i = t - 1 - input_delay
                conv = np.convolve(u, W[:, j])[:n]
                U[first:, col + j] = conv[first - 1 - input_delay:n - 1 - input_delay]
    if tanks:
        U = np.column_stack([U, tank_features(u, tanks, input_delay)])
    return U


def block_matrix(n_input_lags, input_blocks, filters=None):
    """``T`` with ``features = raw_lags @ T``, raw lag ``l`` = ``u[t - 1 - nk - l]``.

    Parameters
    ----------
    n_input_lags : int
        ``nb``, the dense input lags.
    input_blocks : (int, int) or sequence of (int, int), optional
        Checked blocks (see :func:`lag_embed`).
    filters : (tuple of float, int), optional
        Checked filters ``(time constants, kernel length)``.

    Returns
    -------
    ndarray, shape (max(nb + sum(lengths), filter_length), nb + n_blocks + n_filters)
        The identity on the dense lags, ``1/L`` on each block's samples, the filters'
        kernels (:func:`filter_weights`) in their columns.
    """
    lengths = block_lengths(input_blocks)
    nb = n_input_lags
    n_filters = len(filters[0]) if filters else 0
    T = np.zeros((_raw_span(nb, input_blocks, filters), nb + len(lengths) + n_filters))
    T[:nb, :nb] = np.eye(nb)
    row = nb
    for j, length in enumerate(lengths):
        T[row:row + length, nb + j] = 1.0 / length
        row += length
    if filters:
        W = filter_weights(filters)
        T[:W.shape[0], nb + len(lengths):] = W
    return T


def _unpack_data(data, y, dt):
    """``(u, y, dt, segment_starts)`` from an IODataset-like object or arrays."""
    if hasattr(data, "u") and hasattr(data, "y") and hasattr(data, "dt"):
        if y is not None or dt is not None:
            raise TypeError("pass either a dataset or arrays `u`, `y` with `dt`, not both.")
        u, yy = _check_record(data.u, data.y)
        starts = tuple(int(v) for v in getattr(data, "segment_starts", (0,)))
        return u, yy, check_finite_positive("dt", data.dt), starts
    if y is None:
        raise TypeError("`y` is required when `data` is an input array.")
    if dt is None:
        raise TypeError("`dt` (the sample time of the arrays, s) is required when fitting "
                        "on arrays.")
    u, y = _check_record(data, y)
    return u, y, check_finite_positive("dt", dt), (0,)


def _decimate_segments(u, y, starts, factor):
    """Resample each continuous segment; per sample, the start and stop of its segment."""
    bounds = [*starts, u.size]
    pieces = [decimate_io(u[a:b], y[a:b], factor) for a, b in itertools.pairwise(bounds)]
    pieces = [p for p in pieces if p[1].size] or [decimate_io(u, y, factor)]
    lengths = np.array([p[1].size for p in pieces])
    stops = np.cumsum(lengths)
    seg_start = np.repeat(stops - lengths, lengths)
    seg_stop = np.repeat(stops, lengths)
    u = np.concatenate([p[0] for p in pieces])
    y = np.concatenate([p[1] for p in pieces])
    return u, y, (seg_start, seg_stop)
