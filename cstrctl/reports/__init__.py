"""Figures, tables and the multi-page PDF report of a run.

The report knows only result objects: anything with a ``plot()`` method returning a
matplotlib figure becomes a page, tables are lists of rows. Pages are assembled in order
by :class:`Report` and written with matplotlib's ``PdfPages``; each figure can also be
saved as a PNG file.

- ``_pages.py``: :class:`Report`, text and table pages (wrapped text, per-column number
  formats, every page A4 landscape);
- ``_render.py``: drawing the pages into the PDF and PNG files, each figure laid out once,
  in this process or on worker processes whose PDFs are merged in order;
- ``_findings.py``: the findings of a run in sentences, from its summary alone (the
  report's first page);
- ``_identification.py``: the identification pages, tables and the page on which model
  controls and what the correlation-test verdicts mean;
- here: the run report (:func:`run_report`): findings, title, configuration, the sweep and
  closed-loop pages and the closed-loop metrics tables.
"""

from __future__ import annotations

import functools
import re
import textwrap

from cstrctl.reports._findings import (
    CONTROLLER_NAMES,
    NO_FINDINGS,
    findings,
    findings_lines,
    findings_page_lines,
)
from cstrctl.reports._identification import (
    correlation_n_samples,
    correlation_verdict,
    identification_pages,
    identification_tables,
    steady_state_cell,
    structure_cell,
    structure_text,
)
from cstrctl.reports._pages import (
    PAGE_SIZE,
    Report,
    column_formats,
    layout_text,
    table_figure,
    text_figure,
)
from cstrctl.reports._render import write_png

__all__ = [
    "COLOURS",
    "CONTROLLER_NAMES",
    "PAGE_SIZE",
    "Report",
    "closed_loop_figure",
    "column_formats",
    "controller_labels",
    "correlation_n_samples",
    "correlation_verdict",
    "findings",
    "findings_lines",
    "layout_text",
    "nnmpc_model_line",
    "run_report",
    "steady_state_cell",
    "structure_cell",
    "structure_text",
    "table_figure",
    "text_figure",
    "write_png",
]


# ------------------------------------------------------------------ the run report
def _title_lines(result):
    meta = result.metadata
    lines = ["Neural NARX identification and model predictive control of a CSTR",
             "(Shrivastava; MATLAB NN predictive-control CSTR example)", ""]
    lines += [f"run mode        : {'quick' if meta.get('quick') else 'full'}",
              f"git commit      : {meta.get('git_commit') or 'not available'}",
              f"platform        : {meta.get('platform', '')}", "",
              "seeds           :"]
    lines += [f"  {name:<28}{seed}" for name, seed in result.config.seeds().items()]
    lines += ["",
              "package versions:"]
    lines += [f"  {name:<16}{ver}" for name, ver in meta.get("versions", {}).items()]
    timings = meta.get("timings_s", {})
    if timings:
        lines += ["", "stage timings (s):"]
        lines += [f"  {name:<16}{sec:.1f}" for name, sec in timings.items()]
    return lines


def _config_lines(config):
    """Each TOML table of the run's configuration: its name (bold) and its keys on one
    wrapped line, ``key = value; key = value``."""
    def table(name, values):
        scalars = [f"{key} = {value}" for key, value in values.items()
                   if not isinstance(value, dict)]
        lines = [(f"[{name}]", True)] + (["  " + "; ".join(scalars)] if scalars else [])
        for key, value in values.items():
            if isinstance(value, dict):
                lines += table(f"{name}.{key}", value)
        return lines

    lines = []
    for section, values in config.to_dict().items():
        lines += table(section, values)
    return lines


#: Fixed colour per controller, the same on every page.
COLOURS = {"nnmpc": "tab:blue", "lmpc": "tab:orange", "pi": "tab:green", "nmpc": "tab:red",
           "open-loop": "tab:purple"}


def controller_labels(config, models=None):
    """Legend labels naming each controller and its settings.

    Parameters
    ----------
    config : cstrctl.workflow.RunConfig
        The run's configuration (``nnmpc``, ``nmpc``, ``lmpc`` and ``models.nnmpc``).
    models : dict, optional
        ``{name: NARXModel}``; names the NNMPC's network when given.

    Returns
    -------
    dict
        ``{controller: label}``; None for the PI controller (its own label carries its
        tuning).
    """
    def horizons(c):
        return f"N1={c.N1}, N2={c.N2}, Nu={c.Nu}, rho={c.rho:g}"

    name = config.models.nnmpc
    model = ""
    if models and name in models:
        m = models[name]
        model = f"{name} {m.n_network_inputs}-{m.hidden_layer_size}-1 NARX, "
    lmpc = config.lmpc
    return {"nnmpc": f"NNMPC ({model}{horizons(config.nnmpc)}, {config.nnmpc.method})",
            "lmpc": f"linear MPC (linearised at w1={lmpc.operating_input:g}, "
                    f"{horizons(lmpc)})",
            "pi": None,  # the PI controller's own label carries its tuning
            "nmpc": f"ideal NMPC (true plant, {horizons(config.nmpc)}, {config.nmpc.method})",
            "open-loop": "without controller (w1 held at u(-1))"}


def closed_loop_figure(scenario, runs, names, title, labels, measured=False):
    """Output, input and level of several runs of one scenario, one colour per controller.

    Parameters
    ----------
    scenario : str
    runs : dict
        ``{controller: ClosedLoopResult}``.
    names : sequence of str
        Controllers to draw, in order (the first also draws the reference).
    title : str
    labels : dict
        Legend label per controller (:func:`controller_labels`); None keeps the run's.
    measured : bool, default=False
        Keep the noisy measured outputs.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=PAGE_SIZE, layout="constrained",
                             height_ratios=[3, 2, 1.2])
    for i, name in enumerate(names):
        for ax in axes:  # one colour per controller, measured and true output alike
            ax.set_prop_cycle(color=[COLOURS.get(name, "k")])
        runs[name].plot(axes=axes, label=labels.get(name) or runs[name].controller,
                        reference=i == 0)
    if not measured:  # overlays of many noisy records hide the true outputs
        for line in list(axes[0].lines):
            if str(line.get_label()).endswith(", measured"):
                line.remove()
    axes[0].set_title("")
    axes[0].set_ylabel("output $C_b$ (mol/l)")
    axes[1].set_ylabel("input $w_1$ (l/s)")
    axes[2].set_ylabel("level $h$ (dm)")
    axes[2].set_xlabel("time (s)")
    for ax in axes[:2]:
        ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.0, 0.5))
    description = next(iter(runs.values())).metadata.get("scenario", {}).get("description")
    fig.suptitle(f"Scenario {scenario}: {title}" + (f"\n{description}" if description
                                                    else ""))
    return fig


def _file_stem(name):
    """`name` as a file-name part: every run of characters other than letters, digits,
    ``.``, ``_`` and ``-`` becomes one ``-`` ("mismatch k1 x1.1" -> "mismatch-k1-x1.1",
    a custom scenario "ramp/down" -> "ramp-down"), so no figure name needs quoting.

    Parameters
    ----------
    name : str

    Returns
    -------
    str
    """
    return re.sub(r"[^A-Za-z0-9._-]+", "-", str(name)).strip("-") or "unnamed"


def _closed_loop_pages(report, scenario, runs, labels, model_line=""):
    """Figures 7-8 (NNMPC with and without controller) and all controllers overlaid."""
    for key, names, title, measured in (
            ("fig7-8", ("open-loop", "nnmpc"),
             "closed loop with (NNMPC) and without controller, control signal "
             "(figures 7-8)", True),
            ("controllers", tuple(runs), "every controller (true outputs)", False)):
        present = tuple(n for n in names if n in runs)
        if present:
            if model_line and "nnmpc" in present:
                title = f"{title}\n{model_line}"
            report.add(f"closed-loop-{_file_stem(scenario)}-{key}", functools.partial(
                closed_loop_figure, scenario, runs, present, title, labels, measured))


def nnmpc_model_line(config, models):
    """The line naming the NNMPC's prediction model, its structure and sample time.

    Parameters
    ----------
    config : cstrctl.workflow.RunConfig
        The run's configuration (``models.nnmpc`` names the model).
    models : dict
        ``{name: NARXModel}``, the run's fitted models.

    Returns
    -------
    str
        E.g. ``'NNMPC prediction model: control: 24-7-1 NARX (na=2, ..., dt=0.2 s), k_step
        loss'``; empty when the model is not among `models`.
    """
    name = config.models.nnmpc
    if not models or name not in models:
        return ""
    return f"NNMPC prediction model: {structure_text(name, models[name])}"


def _settling_cells(m):
    """The worst settling time at reachable setpoints and the unsettled segments' count.

    An unsettled segment makes the time ``never`` (never a small number that flatters)."""
    n_reachable = len(m.segments) - m.n_unreachable
    return m.max_settling_time_reachable, f"{m.n_unsettled_reachable} of {n_reachable}"


METRICS_HEADER = ["scenario", "controller", "IAE", "IAE at\nreachable*", "ISE",
                  "TV(u)\n(l/s)",
                  "max over-\nshoot (%)", "max settling\ntime (s)*", "unsettled\nsegments*",
                  "max |offset|\n(mol/l)*", "unreach-\nable", "u range\n(l/s)",
                  "failed\nsteps", "solve (ms)\nmedian", "solve (ms)\n95th pct"]


def _metrics_rows(runs_by_scenario):
    rows = []
    for scenario, runs in runs_by_scenario.items():
        for name, res in runs.items():
            m = res.metrics()
            settling, unsettled = _settling_cells(m)
            rows.append([scenario, name, m.iae, m.iae_reachable, m.ise, m.tv_u,
                         m.max_overshoot, settling,
                         unsettled, m.max_abs_offset_reachable,
                         f"{m.n_unreachable} of {len(m.segments)}",
                         f"{m.u_min:.2f}-{m.u_max:.2f}", m.n_failed, m.solve_ms_median,
                         m.solve_ms_p95])
    return rows


def _metrics_pages(report, result, model_line):
    """The closed-loop metrics: one table of the nominal scenarios, one of the mismatch
    scenarios (a plant unlike the design's; ``Scenario.mismatch``)."""
    def mismatched(runs):
        info = next(iter(runs.values())).metadata.get("scenario", {})
        return bool(info.get("plant_mismatch"))

    groups = (("closed-loop-metrics", "Closed-loop metrics, nominal plant", False),
              ("closed-loop-metrics-mismatch",
               "Closed-loop metrics, plant mismatch (the simulated plant differs from the "
               "design's)", True))
    notes = ("IAE and ISE over the whole run (Ts sum of |r - Cb| and (r - Cb)^2, mol/l s and "
             "mol^2/l^2 s), TV(u) = sum |u(k) - u(k-1)| from u(-1); overshoot is the worst "
             "over the setpoint segments. * At the setpoints the simulated plant can hold "
             "(reachable): the IAE over their samples (riding a transient above the peak at one "
             "it cannot hold scores lower IAE there than holding the peak), the worst settling "
             "time ('never' when a segment does not settle "
             "by its end), the segments that do not settle of those reachable, and the worst "
             "|r - Cb| at a segment's end; 'unreachable' counts the setpoints the plant "
             "cannot hold (flagged, not scored). Solve times per controller step."
             + (f" {model_line}." if model_line else ""))
    for name, title, mismatch in groups:
        chosen = {s: runs for s, runs in result.closed_loop.items()
                  if runs and mismatched(runs) == mismatch}
        if chosen:
            report.add(name, functools.partial(
                table_figure, title, METRICS_HEADER, _metrics_rows(chosen), notes=notes),
                png=False)


def _chosen_sizes(result):
    """Which hidden size each model uses, and why (docs/design.md section 2.2)."""
    why = {"paper": "the paper's Table 2 and MATLAB's default",
           "best": "the best recipe's, at its own sample time and inputs",
           "control": "the NNMPC's model, trained on its own records and loss"}
    out = []
    for name, model in result.models.items():
        n_in = model.n_network_inputs
        out.append(f"{name}: {model.hidden_layer_size} ({n_in}-{model.hidden_layer_size}-1; "
                   f"{why.get(name, 'set in [models.' + name + ']')})")
    return out


#: A sweep's best hidden size less than this much (percent of the validation error) ahead
#: of the paper's keeps the paper's size.
SWEEP_KEEP = 5.0


def _sweep_figure(sweep, result):
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    fig, ax = plt.subplots(figsize=PAGE_SIZE, layout="constrained")
    sweep.plot(ax=ax)
    best = sweep.best
    size = best["hidden_layer_size"]
    rows = [r for r in sweep.rows if r["n_output_lags"] == best["n_output_lags"]
            and r["n_input_lags"] == best["n_input_lags"]]
    paper = result.models.get("paper")
    criterion = sweep.criterion.removeprefix("val_").replace("_", "-")
    lines = [f"Lowest validation {criterion} NRMSE: {size} hidden "
             f"units ({best[sweep.criterion]:.4g}) of " + ", ".join(
                 str(r["hidden_layer_size"]) for r in rows) + " tried."]
    if paper is not None:
        at_paper = [r for r in rows if r["hidden_layer_size"] == paper.hidden_layer_size]
        if at_paper and paper.hidden_layer_size != size:
            gap = 100 * (at_paper[0][sweep.criterion] / best[sweep.criterion] - 1)
            lines.append(f"At the paper's {paper.hidden_layer_size} units it is "
                         f"{at_paper[0][sweep.criterion]:.4g}, {gap:.3g} % higher"
                         + (f": within {SWEEP_KEEP:g} %, so the paper's size is kept."
                            if gap <= SWEEP_KEEP else
                            f": more than {SWEEP_KEEP:g} %, yet the models keep their "
                            "configured sizes ([models.NAME] hidden_layer_size)."))
        elif at_paper:
            lines.append(f"That is the paper's size, {size}: the sweep confirms it.")
    lines.append("The sweep checks the paper's choice; it does not set the sizes. Used: "
                 + "; ".join(_chosen_sizes(result)) + ".")
    ax.set_title("Hidden-size sweep of the paper's structure (validation block)\n"
                 + textwrap.fill(" ".join(lines), 150), fontsize=10)
    return fig


def _data_figure(data):
    fig = data.plot()
    fig.axes[0].set_title(f"Identification data (figure 2): {data.n_samples} samples, "
                          f"dt = {data.dt} s")
    return fig


def run_report(result, summary=None):
    """Assemble the pages of a run's report from its result objects.

    Figures are made only when the report is written (:meth:`Report.write`).

    Parameters
    ----------
    result : cstrctl.workflow.RunResult
    summary : dict, optional
        The run's summary (:func:`cstrctl.workflow.summary_dict`); when given, the first
        page states the findings drawn from its numbers (:func:`findings`).

    Returns
    -------
    Report
    """
    report = Report("cstrctl run report")
    if summary is not None:
        report.add("findings", functools.partial(
            text_figure, "Findings of this run",
            findings_page_lines(summary) or [NO_FINDINGS], fontsize=9), png=False)
    report.add("title", functools.partial(text_figure, "cstrctl run report",
                                          _title_lines(result), fontsize=11), png=False)
    report.add("configuration", functools.partial(text_figure, "Configuration",
                                                  _config_lines(result.config)), png=False)
    if result.steady_state_map is not None:
        report.add("steady-state-map", result.steady_state_map.plot)
    if result.data is not None:
        report.add("data", functools.partial(_data_figure, result.data))
    if result.sweep is not None:
        report.add("hidden-size-sweep", functools.partial(_sweep_figure, result.sweep,
                                                          result))
    if result.identification:
        identification_pages(report, result)
        identification_tables(report, result)
    labels = controller_labels(result.config, result.models)
    model_line = nnmpc_model_line(result.config, result.models)
    for scenario, runs in result.closed_loop.items():
        _closed_loop_pages(report, scenario, runs, labels, model_line)
    _metrics_pages(report, result, model_line)
    return report
