"""The points kept for drawing long traces (cstrctl.plotting._display) show the same line."""

from __future__ import annotations

import io

import matplotlib
import numpy as np
import pytest

from cstrctl.plotting._display import DISPLAY_POINTS, envelope, held_points

matplotlib.use("Agg")


def _trace(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.5
    return t, np.cumsum(rng.normal(size=n)) + 5.0 * np.sin(t / 300.0)


@pytest.mark.parametrize("n", [2001, 10_000, 56_000])
def test_envelope_keeps_every_bins_extremes_and_both_ends(n):
    t, y = _trace(n)
    tk, yk = envelope(t, y)
    assert tk.size <= DISPLAY_POINTS
    assert np.all(np.diff(tk) > 0)  # samples of the line, in order, none twice
    index = np.searchsorted(t, tk)
    np.testing.assert_array_equal(t[index], tk)
    np.testing.assert_array_equal(y[index], yk)
    assert index[0] == 0 and index[-1] == n - 1
    # between consecutive kept samples no sample leaves the band the drawn segments span
    # within the bin: each bin's minimum and maximum are kept
    n_bins = DISPLAY_POINTS // 2 - 1
    width = -(-n // n_bins)
    for start in range(0, n, width):
        chunk = y[start:start + width]
        kept = yk[(index >= start) & (index < start + width)]
        assert kept.min() == chunk.min() and kept.max() == chunk.max()


def test_envelope_returns_a_short_line_as_it_is():
    t, y = _trace(DISPLAY_POINTS)
    tk, yk = envelope(t, y)
    np.testing.assert_array_equal(tk, t)
    np.testing.assert_array_equal(yk, y)


def test_envelope_keeps_a_gap():
    t, y = _trace(20_000)
    y[7000:7100] = np.nan
    _, yk = envelope(t, y)
    assert np.isnan(yk).any()
    assert np.isfinite(yk[0]) and np.isfinite(yk[-1])


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"x": np.arange(5.0), "y": np.arange(4.0)}, "one length"),
    ({"x": np.arange(10.0), "y": np.arange(10.0), "max_points": 3}, ">= 4"),
    ({"x": np.arange(10.0), "y": np.arange(10.0), "max_points": True}, ">= 4"),
])
def test_envelope_refuses_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        envelope(**kwargs)


def _held_value(t, y, at):
    """The zero-order-hold value of (t, y) at the times `at`."""
    return y[np.searchsorted(t, at, side="right") - 1]


def test_held_points_give_the_same_staircase():
    rng = np.random.default_rng(1)
    t = np.arange(30_000) * 0.5
    u = np.repeat(rng.uniform(0.5, 4.0, size=300), 100)
    u[5000:5003] = np.nan
    tk, uk = held_points(t, u)
    assert tk.size < 320 and tk[0] == t[0] and tk[-1] == t[-1]
    at = np.linspace(t[0], t[-1], 100_001)
    np.testing.assert_array_equal(_held_value(tk, uk, at), _held_value(t, u, at))


def test_held_points_keep_a_short_signal():
    tk, uk = held_points([0.0, 1.0], [2.0, 2.0])
    np.testing.assert_array_equal(tk, [0.0, 1.0])
    np.testing.assert_array_equal(uk, [2.0, 2.0])


def _pixels(draw):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 2.5), dpi=100)
    draw(ax)
    ax.set_axis_off()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="rgba", dpi=100)
    plt.close(fig)
    width, height = (int(v) for v in fig.get_size_inches() * 100)
    return np.frombuffer(buffer.getvalue(), np.uint8).reshape(height, width, 4)[..., 0]


def test_the_decimated_line_looks_like_the_full_one():
    t, y = _trace(56_000, seed=2)
    limits = (t[0], t[-1]), (np.min(y), np.max(y))

    def draw(points):
        def on(ax):
            ax.plot(*points, color="k", lw=0.8, antialiased=False)
            ax.set_xlim(*limits[0])
            ax.set_ylim(*limits[1])
        return on

    full = _pixels(draw((t, y))) < 128
    shown = _pixels(draw(envelope(t, y))) < 128
    # per pixel column the drawn band (topmost to lowest inked pixel) is the same to a
    # pixel or so (a bin's extremes join the next bin's across a column boundary)
    assert np.array_equal(full.any(axis=0), shown.any(axis=0))
    off = np.maximum(*(np.abs(a - b) for a, b in zip(_band(full), _band(shown),
                                                        strict=True)))
    off = off[full.any(axis=0)]
    assert off.max() <= 3 and np.mean(off <= 1) >= 0.95, np.bincount(off)


def _band(inked):
    """Per pixel column the rows of the topmost and the lowest inked pixel."""
    rows = np.arange(inked.shape[0])[:, None]
    return (np.where(inked, rows, inked.shape[0]).min(axis=0),
            np.where(inked, rows, -1).max(axis=0))
