"""Excitation and reference signals: random steps, APRBS, PRBS, piecewise-constant sequences.

Every signal is a time-first array of ``n_samples`` values at sample time ``dt``; sample
``k`` is held over ``[k dt, (k+1) dt)``. Randomness comes in as a seed or a
``numpy.random.Generator``: the same seed gives the same signal bit for bit.
"""

from __future__ import annotations

import numbers

import numpy as np
from scipy.signal import max_len_seq

from cstrctl._validate import as_float_array, check_finite_positive, check_int, check_rng

__all__ = ["aprbs", "piecewise_constant", "prbs", "random_staircase", "random_steps"]


def _check_bounds(low_name, low, high_name, high):
    for name, value in ((low_name, low), (high_name, high)):
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise TypeError(f"`{name}` must be a real number; got {type(value).__name__}.")
    low = float(low)
    high = float(high)
    if not (np.isfinite(low) and np.isfinite(high) and low < high):
        raise ValueError(f"`{low_name}` must be smaller than `{high_name}`; got "
                         f"{low_name}={low}, {high_name}={high}.")
    return low, high


def _hold_lengths(n_samples, dt, hold_min, hold_max, rng):
    """Random hold lengths in samples, uniform in [hold_min, hold_max] s, covering n_samples."""
    hold_min = check_finite_positive("hold_min", hold_min)
    hold_max = check_finite_positive("hold_max", hold_max)
    if hold_max < hold_min:
        raise ValueError(f"`hold_min` must not exceed `hold_max`; got hold_min={hold_min}, "
                         f"hold_max={hold_max}.")
    # at least one sample per hold; draw enough holds in one go to cover the record
    # (a hold shorter than dt still lasts one sample, so never draw more than n_samples + 1)
    n_holds = int(np.ceil(n_samples * dt / max(hold_min, dt))) + 1
    lengths = np.maximum(np.rint(rng.uniform(hold_min, hold_max, n_holds) / dt), 1)
    while lengths.sum() < n_samples:  # holds rounded down to whole samples fell short
        more = np.rint(rng.uniform(hold_min, hold_max, n_holds) / dt)
        lengths = np.concatenate([lengths, np.maximum(more, 1)])
    return lengths.astype(int)


def _hold_values(values, lengths, n_samples):
    return np.repeat(values, lengths)[:n_samples].astype(float)


def random_steps(n_samples, dt, *, u_min=0.0, u_max=4.0, hold_min=5.0, hold_max=20.0,
                 rng=None):
    """MATLAB-style random steps: each level uniform in ``[u_min, u_max]``, held a random time.

    Parameters
    ----------
    n_samples : int
        Number of samples.
    dt : float
        Sample time (s).
    u_min, u_max : float, default=0.0, 4.0
        Range of the levels.
    hold_min, hold_max : float, default=5.0, 20.0
        Range of the hold durations (s), drawn uniformly and rounded to whole samples.
    rng : int, numpy.random.Generator or None
        Seed or generator.

    Returns
    -------
    ndarray, shape (n_samples,)

    Examples
    --------
    >>> u = random_steps(1000, 0.2, rng=0)
    >>> u.shape, bool(u.min() >= 0 and u.max() <= 4)
    ((1000,), True)
    """
    n_samples = check_int("n_samples", n_samples, minimum=1)
    dt = check_finite_positive("dt", dt)
    u_min, u_max = _check_bounds("u_min", u_min, "u_max", u_max)
    rng = check_rng(rng)
    lengths = _hold_lengths(n_samples, dt, hold_min, hold_max, rng)
    return _hold_values(rng.uniform(u_min, u_max, lengths.size), lengths, n_samples)


def aprbs(n_samples, dt, *, u_min=0.0, u_max=4.0, hold_min=1.0, hold_max=10.0,
          n_levels=None, rng=None):
    """Amplitude-modulated pseudo-random binary sequence (APRBS), optionally multilevel.

    A random switching sequence whose every hold gets a fresh random amplitude. Short
    holds excite the fast dynamics; amplitudes spread over the range excite the
    nonlinearity (Nelles, *Nonlinear System Identification*, 2001, sec. 19.7).

    Parameters
    ----------
    n_samples : int
        Number of samples.
    dt : float
        Sample time (s).
    u_min, u_max : float, default=0.0, 4.0
        Amplitude range.
    hold_min, hold_max : float, default=1.0, 10.0
        Range of the hold durations (s).
    n_levels : int, optional
        If given, amplitudes are drawn from ``n_levels`` equally spaced levels
        (a multilevel sequence) instead of the continuous range.
    rng : int, numpy.random.Generator or None
        Seed or generator.

    Returns
    -------
    ndarray, shape (n_samples,)
    """
    n_samples = check_int("n_samples", n_samples, minimum=1)
    dt = check_finite_positive("dt", dt)
    u_min, u_max = _check_bounds("u_min", u_min, "u_max", u_max)
    rng = check_rng(rng)
    lengths = _hold_lengths(n_samples, dt, hold_min, hold_max, rng)
    if n_levels is None:
        amplitudes = rng.uniform(u_min, u_max, lengths.size)
    else:
        n_levels = check_int("n_levels", n_levels, minimum=2)
        amplitudes = rng.choice(np.linspace(u_min, u_max, n_levels), lengths.size)
    return _hold_values(amplitudes, lengths, n_samples)


def prbs(n_samples, dt, *, u_min=0.0, u_max=4.0, clock=1.0, n_bits=10, rng=None):
    """Maximum-length pseudo-random binary sequence between two levels.

    Parameters
    ----------
    n_samples : int
        Number of samples.
    dt : float
        Sample time (s).
    u_min, u_max : float, default=0.0, 4.0
        The two levels.
    clock : float, default=1.0
        Clock period of the sequence (s), rounded to whole samples: the shortest hold.
    n_bits : int, default=10
        Register length; the sequence repeats after ``2**n_bits - 1`` clock periods.
    rng : int, numpy.random.Generator or None
        Seed or generator for the (non-zero) initial register state.

    Returns
    -------
    ndarray, shape (n_samples,)

    Notes
    -----
    The bits come from :func:`scipy.signal.max_len_seq`.
    """
    n_samples = check_int("n_samples", n_samples, minimum=1)
    dt = check_finite_positive("dt", dt)
    u_min, u_max = _check_bounds("u_min", u_min, "u_max", u_max)
    clock = check_finite_positive("clock", clock)
    n_bits = check_int("n_bits", n_bits, minimum=2)
    if n_bits > 32:  # the largest register with known taps in scipy.signal.max_len_seq
        raise ValueError(f"`n_bits` must be an integer <= 32; got {n_bits}.")
    rng = check_rng(rng)
    per_bit = max(round(clock / dt), 1)
    state = rng.integers(0, 2, n_bits)
    if not state.any():
        state[0] = 1
    n_bits_needed = -(-n_samples // per_bit)
    bits, _ = max_len_seq(n_bits, state=state, length=n_bits_needed)
    return np.where(np.repeat(bits, per_bit)[:n_samples] > 0, u_max, u_min).astype(float)


def piecewise_constant(values, hold, dt):
    """Hold each value for its duration.

    Parameters
    ----------
    values : array_like, shape (n_levels,)
        The levels in order.
    hold : float or array_like, shape (n_levels,)
        Duration of each level (s); one number holds every level equally long. Each
        duration must be a whole number of samples (to 1e-9).
    dt : float
        Sample time (s).

    Returns
    -------
    ndarray, shape (n_samples,)

    Examples
    --------
    >>> piecewise_constant([1.0, 2.0], [0.4, 0.6], 0.2)
    array([1., 1., 2., 2., 2.])
    """
    values = as_float_array("values", values, shape=(None,))
    dt = check_finite_positive("dt", dt)
    hold = np.asarray(hold, dtype=float)
    if hold.shape not in ((), values.shape):
        raise ValueError(f"`hold` must be a number or have the shape of `values` "
                         f"{values.shape}; got {hold.shape}.")
    hold = np.broadcast_to(hold, values.shape)
    if values.size == 0:
        raise ValueError("`values` must hold at least one level; got an empty array.")
    if not np.all(np.isfinite(hold) & (hold > 0)):
        raise ValueError(f"`hold` must be finite durations > 0; got {hold}.")
    lengths = np.rint(hold / dt)
    if not np.allclose(lengths * dt, hold, rtol=0, atol=1e-9 * max(1.0, hold.max())):
        raise ValueError(f"`hold` must be whole multiples of dt={dt}; got {hold}.")
    return np.repeat(values, lengths.astype(int))


def random_staircase(n_samples, dt, *, low=20.0, high=23.0, hold=20.0, rng=None):
    """A reference that jumps to a new level uniform in ``[low, high]`` every `hold` s.

    The ``matlab-demo`` scenario's reference.

    Parameters
    ----------
    n_samples : int
        Number of samples.
    dt : float
        Sample time (s).
    low, high : float, default=20.0, 23.0
        Range of the levels.
    hold : float, default=20.0
        Duration of each level (s).
    rng : int, numpy.random.Generator or None
        Seed or generator.

    Returns
    -------
    ndarray, shape (n_samples,)
    """
    n_samples = check_int("n_samples", n_samples, minimum=1)
    dt = check_finite_positive("dt", dt)
    low, high = _check_bounds("low", low, "high", high)
    hold = check_finite_positive("hold", hold)
    rng = check_rng(rng)
    per_level = max(round(hold / dt), 1)
    n_levels = -(-n_samples // per_level)
    return np.repeat(rng.uniform(low, high, n_levels), per_level)[:n_samples]
