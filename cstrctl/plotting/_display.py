"""The points of a long trace that a figure can show (for drawing only, never for numbers).

A line of 10 000 or 56 000 samples drawn across a few hundred pixels puts tens of samples
on every pixel column; matplotlib still transforms, clips and writes each of them (the
PDF's path holds every vertex, and a legend at ``loc='best'`` tests every vertex against
its candidate boxes). :func:`envelope` keeps, in each of ``max_points // 2`` consecutive
bins, the smallest and the largest sample, so the drawn band of values is the same as with
every point (the classic min-max decimation of plotting tools); :func:`held_points` keeps
only the samples where a held (zero-order-hold) signal changes, which draws exactly the
same staircase.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DISPLAY_POINTS", "envelope", "held_points"]

#: Most points of one decimated line: 1000 bins of a minimum and a maximum, two per pixel
#: column of a full-width axes on the report's A4 page at 100 dpi (about 1000 pixels).
DISPLAY_POINTS = 2000


def envelope(x, y, max_points=DISPLAY_POINTS):
    """The samples of a line that keep its look: per bin the smallest and largest value.

    Parameters
    ----------
    x, y : array_like, shape (n_samples,)
        The line (``x`` increasing, e.g. time); ``y`` may hold NaN (a gap).
    max_points : int, default=DISPLAY_POINTS
        Most points kept (at least 4); a line with no more samples is returned as it is.

    Returns
    -------
    x, y : ndarray
        The kept samples in their order: the first and the last sample, in each bin the
        samples with the smallest and the largest value and the first NaN (so that a gap
        stays a gap).

    Raises
    ------
    ValueError
        If `x` and `y` differ in length or `max_points` is below 4.
    """
    x, y = np.asarray(x), np.asarray(y)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"`x` and `y` must be 1-d of one length; got {x.shape} and "
                         f"{y.shape}.")
    if isinstance(max_points, bool) or not isinstance(max_points, int | np.integer) \
            or max_points < 4:
        raise ValueError(f"`max_points` must be an integer >= 4; got {max_points!r}.")
    n = y.size
    if n <= max_points:
        return x, y
    n_bins = max_points // 2 - 1  # room for the first and the last sample
    width = -(-n // n_bins)
    padded = np.full(n_bins * width, np.nan)
    padded[:n] = y
    bins = padded.reshape(n_bins, width)
    missing = np.isnan(bins)
    starts = width * np.arange(n_bins)
    lowest = starts + np.argmin(np.where(missing, np.inf, bins), axis=1)
    highest = starts + np.argmax(np.where(missing, -np.inf, bins), axis=1)
    gaps = (starts + np.argmax(missing, axis=1))[missing.any(axis=1)]
    keep = np.unique(np.concatenate([[0, n - 1], lowest, highest, gaps]))
    keep = keep[keep < n]
    return x[keep], y[keep]


def held_points(x, y):
    """The samples of a held signal where it changes: the same staircase, drawn with
    ``step(..., where='post')``.

    Parameters
    ----------
    x, y : array_like, shape (n_samples,)
        Sample times and the value held from each sample time to the next.

    Returns
    -------
    x, y : ndarray
        The first sample, every sample whose value differs from the one before (NaN
        counts as differing) and the last sample.

    Raises
    ------
    ValueError
        If `x` and `y` differ in length.
    """
    x, y = np.asarray(x), np.asarray(y)
    if x.shape != y.shape or x.ndim != 1:
        raise ValueError(f"`x` and `y` must be 1-d of one length; got {x.shape} and "
                         f"{y.shape}.")
    if y.size <= 2:
        return x, y
    changed = np.ones(y.size, dtype=bool)
    changed[1:-1] = ~(y[1:-1] == y[:-2])
    return x[changed], y[changed]
