"""Figures of a robustness sweep (:mod:`cstrctl.sweep`): spread, tails and each axis's effect.

Every function takes the sweep's results table (a pandas DataFrame, one row per case, as
``DIR/results.parquet`` holds it) and draws the cases whose ``status`` is ``ok``.
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["METRIC_LABELS", "factor_effects_plot", "metric_distributions_plot",
           "tail_plot"]

#: Axis labels (with units) of the metrics the figures show.
METRIC_LABELS = {"iae": "IAE (mol/l s)", "tv_u": "TV(u) (l/s)", "ise": "ISE (mol²/l² s)",
                 "max_abs_offset_reachable": "max |offset| at reachable setpoints (mol/l)",
                 "max_overshoot": "max overshoot (%)"}
#: Most distinct values of a numeric axis drawn one by one; more are binned.
MAX_LEVELS = 12
#: Bins of a numeric axis with many values (a Latin hypercube's).
N_BINS = 6


def _log_scale(values):
    """A log axis for positive values spread over more than a decade, at most six."""
    values = values[np.isfinite(values)]
    if not values.size or np.any(values <= 0):
        return False
    ratio = values.max() / values.min()
    return 10 < ratio < 1e6


def _ok(table):
    return table[table["status"] == "ok"]


def _controllers(table):
    return list(dict.fromkeys(table["controller"]))


def _per_controller(table, names, metric):
    """The finite values of `metric`, one array per controller of `names`."""
    return [table.loc[table["controller"] == c, metric].dropna().to_numpy() for c in names]


def _metric_panels(fig, n):
    """`fig` (a new one when None) and `n` axes side by side on it, one per metric."""
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    if fig is None:
        fig = plt.figure(figsize=(5.5 * n, 4.5), layout="constrained")
    return fig, fig.subplots(1, n, squeeze=False)[0]


def metric_distributions_plot(table, metrics=("iae", "tv_u"), *, fig=None):
    """Box plots of each metric per controller, across every case of the design.

    Parameters
    ----------
    table : pandas.DataFrame
        The sweep's results.
    metrics : sequence of str, default=('iae', 'tv_u')
        Columns, one panel each (log scale when every value is positive).
    fig : matplotlib.figure.Figure, optional
        Figure to draw on; a new one when omitted.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ok = _ok(table)
    names = _controllers(ok)
    fig, axes = _metric_panels(fig, len(metrics))
    for ax, metric in zip(axes, metrics, strict=True):
        data = _per_controller(ok, names, metric)
        ax.boxplot(data, showfliers=True, whis=(5, 95))
        ax.set_xticks(range(1, len(names) + 1), names)
        counts = [len(d) for d in data]
        if _log_scale(np.concatenate([d for d in data if len(d)] or [np.zeros(1)])):
            ax.set_yscale("log")
        ax.set_ylabel(METRIC_LABELS.get(metric, metric))
        ax.set_xlabel("controller")
        low, high = min(counts, default=0), max(counts, default=0)
        ax.set_title(f"{METRIC_LABELS.get(metric, metric).split(' (')[0]} across the design "
                     f"({low if low == high else f'{low}-{high}'} cases each)", fontsize=10)
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle("Spread per controller (box: quartiles, whiskers: 5th-95th percentile)")
    return fig


def tail_plot(table, metrics=("iae", "tv_u"), *, fig=None):
    """Median, 95th percentile and worst case of each metric per controller (bars).

    Parameters
    ----------
    table : pandas.DataFrame
        The sweep's results.
    metrics : sequence of str, default=('iae', 'tv_u')
        Columns, one panel each.
    fig : matplotlib.figure.Figure, optional
        Figure to draw on; a new one when omitted.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ok = _ok(table)
    names = _controllers(ok)
    fig, axes = _metric_panels(fig, len(metrics))
    x = np.arange(len(names))
    for ax, metric in zip(axes, metrics, strict=True):
        groups = _per_controller(ok, names, metric)
        stats = {"median": [np.median(g) if len(g) else np.nan for g in groups],
                 "95th percentile": [np.percentile(g, 95) if len(g) else np.nan
                                     for g in groups],
                 "worst": [np.max(g) if len(g) else np.nan for g in groups]}
        for j, (label, values) in enumerate(stats.items()):
            ax.bar(x + (j - 1) * 0.27, values, width=0.27, label=label)
        ax.set_xticks(x, names)
        ax.set_xlabel("controller")
        ax.set_ylabel(METRIC_LABELS.get(metric, metric))
        if _log_scale(np.array([v for values in stats.values() for v in values])):
            ax.set_yscale("log")
        ax.grid(True, axis="y", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Tails per controller: median, 95th percentile and worst case")
    return fig


def _levels(column):
    """Levels of an axis: its values, or bins of a numeric axis with many values."""
    values = column.dropna()
    numeric = values.dtype.kind in "fiu"
    distinct = sorted(values.unique()) if numeric else list(dict.fromkeys(values))
    if not numeric or len(distinct) <= MAX_LEVELS:
        return numeric, [(v, column == v) for v in distinct]
    edges = np.quantile(values.to_numpy(dtype=float), np.linspace(0, 1, N_BINS + 1))
    out = []
    for lo, hi in itertools.pairwise(edges):
        inside = (column >= lo) & ((column < hi) | (column == edges[-1]))
        out.append((float(column[inside].median()), inside))
    return numeric, out


def factor_effects_plot(table, factors, metric="iae", *, fig=None):
    """The effect of each axis: the metric's median per controller at each value, a panel each.

    Parameters
    ----------
    table : pandas.DataFrame
        The sweep's results.
    factors : sequence of str
        Columns of the axes (``noise_std``, ``mismatch.k1``, ``mpc.N2``, ``mismatch``...);
        a numeric axis with more than :data:`MAX_LEVELS` values (a Latin hypercube's) is
        binned by quantiles and drawn at each bin's median.
    metric : str, default='iae'
        The column drawn.
    fig : matplotlib.figure.Figure, optional
        Figure to draw on; a new one when omitted.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    ok = _ok(table)
    names = _controllers(ok)
    factors = list(factors) or ["controller"]
    ncols = min(3, len(factors))
    nrows = -(-len(factors) // ncols)
    if fig is None:
        fig = plt.figure(figsize=(4.8 * ncols, 3.6 * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax, factor in zip(axes, factors, strict=False):
        numeric, levels = _levels(ok[factor])
        positions = [v for v, _ in levels] if numeric else list(range(len(levels)))
        for name in names:
            mine = ok["controller"] == name
            medians = [ok.loc[mine & inside.fillna(False), metric].median()
                       for _, inside in levels]
            ax.plot(positions, medians, marker="o", label=name)
        if not numeric:
            ax.set_xticks(positions, [str(v) for v, _ in levels], rotation=30, ha="right",
                          fontsize=7)
        ax.set_xlabel(factor)
        ax.set_ylabel(f"median {METRIC_LABELS.get(metric, metric)}")
        ax.grid(True, alpha=0.3)
    for ax in axes[len(factors):]:
        ax.axis("off")
    axes[0].legend(fontsize=8, title="controller", title_fontsize=8)
    fig.suptitle(f"Effect of each axis on {METRIC_LABELS.get(metric, metric).split(' (')[0]} "
                 f"(median over the other axes)")
    return fig
