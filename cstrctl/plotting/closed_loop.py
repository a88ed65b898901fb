"""The figure of one closed-loop run: output with reference, control signal and level.

Takes a :class:`~cstrctl.simulation.ClosedLoopResult` (any object with its attributes
``t, y, y_measured, u, r, h, u_bounds, scenario, controller``).
"""

from __future__ import annotations

import numpy as np

from cstrctl.plotting._display import held_points

__all__ = ["plot_closed_loop"]


def plot_closed_loop(result, axes=None, *, label=None, reference=True):
    """Output with reference, control signal and level against time.

    Parameters
    ----------
    result : ClosedLoopResult
        The run to draw.
    axes : sequence of 3 matplotlib Axes, optional
        Where to draw (e.g. to overlay several controllers); a new figure if omitted.
    label : str, optional
        Legend entry; default the controller label.
    reference : bool, default=True
        Draw the reference (turn off when overlaying runs of one scenario).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    if axes is None:
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7),
                                 layout="constrained")
    else:
        fig = axes[0].figure
    label = result.controller if label is None else label
    ax_y, ax_u, ax_h = axes
    if reference:
        ax_y.step(*held_points(result.t, result.r), where="post", color="k", ls="--", lw=1,
                  label="reference")
    if np.any(result.y_measured != result.y):
        ax_y.plot(result.t, result.y_measured, lw=0.5, alpha=0.4, label=f"{label}, measured")
    ax_y.plot(result.t, result.y, label=label)
    ax_y.set_ylabel("Cb (mol/l)")
    ax_y.set_title(f"scenario {result.scenario}")
    ax_y.legend(fontsize="small")
    ax_u.step(*held_points(result.t, result.u), where="post", label=label)  # same staircase
    for bound in result.u_bounds:
        ax_u.axhline(bound, color="0.6", ls=":", lw=1)
    ax_u.set_ylabel("w1 (l/s)")
    ax_h.plot(result.t, result.h, label=label)
    ax_h.set_ylabel("level h (dm)")
    ax_h.set_xlabel("t (s)")
    return fig
