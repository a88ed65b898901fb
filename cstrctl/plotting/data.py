"""Figures of identification records (:class:`cstrctl.data.IODataset`)."""

from __future__ import annotations

from cstrctl.plotting._display import envelope, held_points

__all__ = ["dataset_plot"]


def dataset_plot(data, ax=None):
    """The input-output record (the paper's figure 2): ``w1`` and ``Cb`` against time.

    Parameters
    ----------
    data : IODataset
        Any object with ``t``, ``u``, ``y`` (columns), ``dt``, ``n_samples`` and
        ``segment_starts``; a dotted line marks every restart of the plant.
    ax : sequence of two matplotlib.axes.Axes, optional
        Axes of the input and of the output; a new figure when omitted.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    if ax is None:
        fig, ax = plt.subplots(2, 1, sharex=True, figsize=(8, 4.5))
    else:
        fig = ax[0].figure
    # drawn from the samples where the input changes and the output's min-max envelope
    # (_display.py): the same look, far fewer points for a long record
    ax[0].step(*held_points(data.t, data.u[:, 0]), where="post", lw=0.8)
    ax[0].set_ylabel("input $w_1$ (l/s)")
    ax[1].plot(*envelope(data.t, data.y[:, 0]), lw=0.8)
    ax[1].set_ylabel("output $C_b$ (mol/l)")
    ax[1].set_xlabel("time (s)")
    for start in data.segment_starts[1:]:
        for a in ax:
            a.axvline(start * data.dt, color="0.6", ls=":", lw=0.8)
    ax[0].set_title(f"Identification data: {data.n_samples} samples, dt = {data.dt} s")
    fig.tight_layout()
    return fig
