"""Figures of the plant: the steady-state map (all branches, the peak, the gain).

Takes the result object (duck typed: ``w1``, ``Cb``, ``gain``, ``peak`` as in
:class:`cstrctl.plant.SteadyStateMap`) and imports no computing module of cstrctl.
"""

from __future__ import annotations

import numpy as np

__all__ = ["steady_state_map_plot"]

#: The gain panel's vertical range is that of the gain for w1 from here (l/s) up.
_GAIN_FROM = 0.5

_BRANCHES = (("upper branch", "-"), ("middle branch (unstable)", "--"), ("lower branch", ":"))


def steady_state_map_plot(ss_map):
    """Steady-state concentration (all branches) and gain against ``w1``.

    Parameters
    ----------
    ss_map : SteadyStateMap
        Inputs ``w1`` (n,), concentrations ``Cb`` (n, 3) by decreasing value (NaN where a
        branch does not exist), the upper branch's ``gain`` (n,) and the ``peak``
        (a steady state with ``w1`` and ``Cb``).

    Returns
    -------
    matplotlib.figure.Figure
        Two panels: ``Cb`` with an inset zoomed on the upper branch near the peak, and the
        signed gain on a linear axis whose range is the gain's for ``w1 >= 0.5`` (the
        larger gains at smaller inputs, up to about 112 mol s/l^2, are annotated).
    """
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    m = ss_map
    fig, (ax, axg) = plt.subplots(2, 1, sharex=True, figsize=(8, 6),
                                  gridspec_kw={"height_ratios": [3, 2]})
    for j, (label, style) in enumerate(_BRANCHES):
        if np.any(np.isfinite(m.Cb[:, j])):
            ax.plot(m.w1, m.Cb[:, j], style, color="C0", label=label)
    ax.plot(m.peak.w1, m.peak.Cb, "o", color="C3",
            label=f"peak: $C_b$ = {m.peak.Cb:.3f} at $w_1$ = {m.peak.w1:.3f}")
    ax.axvline(m.peak.w1, ymin=0.66, color="C3", lw=0.8, ls=":")  # above the inset
    ax.set_ylabel("steady-state $C_b$ (mol/l)")
    ax.set_title("Steady-state map of the CSTR")
    ax.legend(loc="center left", bbox_to_anchor=(0.68, 0.45), fontsize=7)
    zoom = ax.inset_axes((0.22, 0.1, 0.4, 0.5))
    zoom.plot(m.w1, m.Cb[:, 0], color="C0")
    zoom.plot(m.peak.w1, m.peak.Cb, "o", color="C3")
    zoom.axvline(m.peak.w1, color="C3", lw=0.8, ls=":")
    zoom.set_xlim(0.5, m.w1[-1])
    zoom.set_ylim(m.Cb[-1, 0] - 0.3, m.peak.Cb + 0.2)
    zoom.set_title("upper branch near the peak", fontsize=7)
    zoom.tick_params(labelsize=7)
    axg.plot(m.w1, m.gain, color="C1", label="signed gain of the upper branch")
    axg.axhline(0.0, color="0.4", lw=0.8)
    axg.axvline(m.peak.w1, color="C3", lw=0.8, ls=":", label="gain sign change (peak)")
    # a linear axis (no log-axis artefacts), zoomed on the operating range: the gain
    # grows without bound as w1 -> 0, where the level empties
    shown = np.isfinite(m.gain) & (m.w1 >= _GAIN_FROM)
    if np.any(shown):
        low, high = float(np.min(m.gain[shown])), float(np.max(m.gain[shown]))
        pad = 0.08 * (high - low or 1.0)
        axg.set_ylim(min(low, 0.0) - pad, high + pad)
        off = np.isfinite(m.gain) & (m.gain > high + pad)
        if np.any(off):
            k = int(np.argmax(np.where(off, m.gain, -np.inf)))
            axg.annotate(f"rises to {m.gain[k]:.0f} at $w_1$ = {m.w1[k]:.2f} (off the axis)",
                         xy=(_GAIN_FROM, high + pad), xytext=(_GAIN_FROM + 0.3, high),
                         fontsize=7, arrowprops={"arrowstyle": "->", "color": "0.4"})
    axg.grid(True, alpha=0.3)
    axg.set_ylabel("gain $dC_b/dw_1$ (mol s/l$^2$)")
    axg.set_xlabel("feed flow $w_1$ (l/s)")
    axg.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig
