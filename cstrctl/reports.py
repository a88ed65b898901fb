"""Figures, tables and the multi-page PDF report of a run.

The report knows only result objects: anything with a ``plot()`` method returning a
matplotlib figure becomes a page, tables are lists of rows. Pages are assembled in order
by :class:`Report` and written with matplotlib's ``PdfPages``; each figure can also be
saved as a PNG file.
"""

from __future__ import annotations

import math
import os

__all__ = ["Report", "TeXNotFoundError", "check_tex", "notebook_pdfs", "run_report",
           "structure_text", "table_figure", "text_figure", "write_png"]

#: Page size of text and table pages (inches, A4 landscape).
PAGE_SIZE = (11.69, 8.27)


def _fmt(value):
    """Format one table cell: numbers to 4 significant digits."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):
            return f"{value:.3e}"
        return f"{value:.4g}"
    return str(value)


def text_figure(title, lines, *, fontsize=9):
    """A page of monospaced text (title page, configuration listing).

    Parameters
    ----------
    title : str
        Page title.
    lines : list of str
        Text lines; long listings are split over two columns.
    fontsize : float, default=9

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=PAGE_SIZE)
    fig.text(0.05, 0.95, title, fontsize=16, weight="bold", va="top")
    per_column = 58
    columns = [lines[i:i + per_column] for i in range(0, max(len(lines), 1), per_column)]
    width = 0.9 / max(len(columns), 1)
    for i, column in enumerate(columns[:2]):
        fig.text(0.05 + i * width, 0.89, "\n".join(column), family="monospace",
                 fontsize=fontsize, va="top")
    return fig


def table_figure(title, header, rows, *, notes=None, col_widths=None):
    """A page with one table.

    Parameters
    ----------
    title : str
    header : list of str
        Column names.
    rows : list of list
        Cells; floats are shown with 4 significant digits.
    notes : str, optional
        A paragraph below the table (definitions, units).
    col_widths : list of float, optional
        Relative column widths.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=PAGE_SIZE)
    fig.text(0.05, 0.95, title, fontsize=15, weight="bold", va="top")
    ax = fig.add_axes((0.04, 0.12, 0.92, 0.76))
    ax.axis("off")
    cells = [[_fmt(v) for v in row] for row in rows] or [["-"] * len(header)]
    height = min(0.06, 0.95 / (len(cells) + 1))
    table = ax.table(cellText=cells, colLabels=list(header), loc="upper center",
                     cellLoc="center", colWidths=col_widths)
    table.auto_set_font_size(False)
    table.set_fontsize(8 if len(header) > 8 else 9)
    two_lines = any("\n" in h for h in header)
    for (row, _), cell in table.get_celld().items():
        cell.set_height(height * (1.8 if row == 0 and two_lines else 1.0))
        if row == 0:
            cell.set_text_props(weight="bold")
            cell.set_facecolor("0.9")
    if notes:
        fig.text(0.05, 0.06, notes, fontsize=8, va="bottom", wrap=True)
    return fig


def write_png(fig, path, *, dpi=110):
    """Save `fig` as a PNG file at `path`."""
    fig.savefig(os.fspath(path), dpi=dpi, format="png")


class Report:
    """An ordered collection of named pages, written to one PDF and to PNG files.

    Parameters
    ----------
    title : str
        Written into the PDF's metadata.

    Examples
    --------
    >>> report = Report("example")
    >>> _ = report.add("notes", text_figure("Notes", ["one line"]))
    >>> report.n_pages
    1
    """

    def __init__(self, title):
        self.title = str(title)
        self._pages = []  # (name, figure, png)

    @property
    def n_pages(self):
        """Number of pages added so far (one per figure)."""
        return len(self._pages)

    @property
    def names(self):
        """Names of the pages, in order."""
        return [name for name, _, _ in self._pages]

    def add(self, name, fig, *, png=True):
        """Append a figure as a page; with `png` it is also saved as ``name.png``.

        Returns
        -------
        matplotlib.figure.Figure
            `fig`, for chaining.
        """
        if any(name == other for other, _, _ in self._pages):
            raise ValueError(f"a page named {name!r} exists already.")
        self._pages.append((str(name), fig, bool(png)))
        return fig

    def write(self, folder, *, pdf_name="report.pdf", metadata=None):
        """Write ``pdf_name`` and the PNG files into `folder` and close the figures.

        Parameters
        ----------
        folder : str or os.PathLike
            Existing folder (the workflow passes a temporary one and moves the files).
        pdf_name : str, default='report.pdf'
        metadata : dict, optional
            PDF metadata (``Subject``, ``Keywords``, ...).

        Returns
        -------
        dict
            ``{"pdf": path, "pngs": [paths], "n_pages": int}``.
        """
        import matplotlib.pyplot as plt
        from matplotlib.backends.backend_pdf import PdfPages

        folder = os.fspath(folder)
        pdf_path = os.path.join(folder, pdf_name)
        pngs = []
        info = {"Title": self.title, "Creator": "cstrctl", **(metadata or {})}
        try:
            with PdfPages(pdf_path, metadata=info) as pdf:
                for name, fig, png in self._pages:
                    pdf.savefig(fig)
                    if png:
                        path = os.path.join(folder, f"{name}.png")
                        write_png(fig, path)
                        pngs.append(path)
                n_pages = pdf.get_pagecount()
        finally:
            for _, fig, _ in self._pages:
                plt.close(fig)
        return {"pdf": pdf_path, "pngs": pngs, "n_pages": n_pages}


# ------------------------------------------------------------------ the run report
def _title_lines(result):
    meta = result.metadata
    seeds = result.config.seeds
    lines = ["Neural NARX identification and model predictive control of a CSTR",
             "(Shrivastava; MATLAB NN predictive-control CSTR example)", ""]
    lines += [f"run mode        : {'quick' if meta.get('quick') else 'full'}",
              f"git commit      : {meta.get('git_commit') or 'not available'}",
              f"platform        : {meta.get('platform', '')}", "",
              "seeds           : " + ", ".join(f"{k} = {v}" for k, v in
                                               vars(seeds).items()), "",
              "package versions:"]
    lines += [f"  {name:<14}{ver}" for name, ver in meta.get("versions", {}).items()]
    timings = meta.get("timings_s", {})
    if timings:
        lines += ["", "stage timings (s):"]
        lines += [f"  {name:<14}{sec:.1f}" for name, sec in timings.items()]
    return lines


def _config_lines(config):
    lines = []
    for section, values in config.to_dict().items():
        lines.append(f"[{section}]")
        lines += [f"  {key} = {value}" for key, value in values.items()]
    return lines


def _closed_loop_pages(report, scenario, runs):
    """Figures 7-8 (NNMPC with and without controller) and all controllers overlaid."""
    import matplotlib.pyplot as plt

    for key, names, title in (
            ("fig7-8", ("open-loop", "nnmpc"),
             "with (NNMPC) and without controller (figures 7-8)"),
            ("controllers", tuple(runs), "every controller")):
        present = [n for n in names if n in runs]
        if not present:
            continue
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8.27, 9.5),
                                 layout="constrained", height_ratios=[3, 2, 1.3])
        for i, name in enumerate(present):
            runs[name].plot(axes=axes, label=_legend_label(name, runs[name]),
                            reference=i == 0)
        axes[0].set_title("")
        axes[0].set_ylabel("output $C_b$ (mol/l)")
        axes[1].set_ylabel("input $w_1$ (l/s)")
        axes[2].set_ylabel("level $h$")
        axes[2].set_xlabel("time (s)")
        axes[0].legend(fontsize=7, loc="best")
        axes[1].legend(fontsize=7, loc="best")
        fig.suptitle(f"Scenario {scenario}: {title}")
        report.add(f"closed-loop-{scenario}-{key}", fig)


def _legend_label(name, res):
    label = str(res.controller)
    return label if name in label.lower() else f"{name}: {label}"


def _metrics_table(result):
    header = ["scenario", "controller", "IAE", "ISE", "TV(u)", "max over-\nshoot (%)",
              "max settling\ntime (s)", "max\n|offset|", "u min\n(l/s)", "u max\n(l/s)",
              "failed\nsteps", "solve (ms)\nmedian", "solve (ms)\n95th pct"]
    rows = []
    for scenario, runs in result.closed_loop.items():
        for name, res in runs.items():
            m = res.metrics()
            rows.append([scenario, name, m.iae, m.ise, m.tv_u, m.max_overshoot,
                         m.max_settling_time, m.max_abs_offset, m.u_min, m.u_max,
                         m.n_failed, m.solve_ms_median, m.solve_ms_p95])
    return header, rows


def structure_text(name, model):
    """E.g. ``'paper: 4-7-1 NARX (na=2, nb=2, nk=0), one_step loss'``."""
    n_in = model.n_output_lags + model.n_input_lags
    return (f"{name}: {n_in}-{model.hidden_layer_size}-1 NARX (na={model.n_output_lags}, "
            f"nb={model.n_input_lags}, nk={model.input_delay}), {model.loss} loss")


_KINDS = (("one_step", "one-step-ahead (figures 4-5)"), ("k_step", "k-step-ahead"),
          ("free_run", "free-run simulation"))


def _identification_pages(report, result):
    for name, val in result.identification.items():
        text = structure_text(name, result.models[name])
        for kind, title in _KINDS:
            fig = val.plot(kind)
            if kind == "k_step":
                title = f"{val.k}-step-ahead (the controller's N2)"
            fig.suptitle(f"{text}\n{title} prediction on training, validation and test "
                         "data")
            report.add(f"validation-{name}-{kind.replace('_', '-')}", fig)
        fig = val.plot_correlations("test")
        fig.suptitle(f"{text}\nBillings-Voon (and Billings-Zhu) correlation tests of the "
                     f"one-step residuals, test data (N = {val.correlation['test'].n_samples})")
        report.add(f"correlation-{name}", fig)


def _identification_tables(report, result):
    header = ["structure", "weights"] + [f"{kind}\n{part}" for part in ("train", "val", "test")
                                         for kind in ("1-step", "k-step", "free run")] + \
        ["Billings\ntest data", "Billings\ntraining"]
    rows = []
    for name, val in result.identification.items():
        model = result.models[name]
        n_in = model.n_output_lags + model.n_input_lags
        row = [f"{name} ({n_in}-{model.hidden_layer_size}-1)",
               model.hidden_layer_size * (n_in + 2) + 1]
        for record in ("training", "validation", "test"):
            row += [val.statistics(record, kind).nrmse for kind, _ in _KINDS]
        for record in ("test", "training"):
            tests = val.correlation[record]
            row.append(f"{len(tests) - len(tests.failed)}/{len(tests)} "
                       f"{'pass' if tests.passed else 'FAIL'}")
        rows.append(row)
    k = next(iter(result.identification.values())).k if result.identification else 0
    report.add("identification-statistics", table_figure(
        "Identification statistics: NRMSE = RMSE / std(y)", header, rows,
        notes=f"NRMSE of one-step, {k}-step-ahead and free-run predictions on the training "
              "block, the validation block (last 25 % of the record) and the separate test "
              "record; 0 is perfect, 1 is no better than the mean. Billings: correlation "
              "tests passed (of 5 Billings-Voon + 2 Billings-Zhu) and the overall verdict at "
              "family-wise level 5 % (Bonferroni)."), png=False)
    header = ["structure", "record"] + [t.text for t in
                                        next(iter(result.identification.values()))
                                        .correlation["test"]]
    rows = []
    for name, val in result.identification.items():
        for record in ("training", "test"):
            rows.append([name, record] + [
                f"{t.n_outside}/{t.n_counted} (<= {t.threshold}) "
                f"{'pass' if t.passed else 'FAIL'}" for t in val.correlation[record]])
    report.add("billings-tests", table_figure(
        "Correlation tests: lags outside the 95 % band / lags counted (allowed)", header,
        rows, notes="Band +-1.96/sqrt(N), correlations with the mean removed. A test "
                    "fails when more lags fall outside than a white residual would give "
                    "with probability 5 % (the count's null distribution accounts for "
                    "correlated lags)."), png=False)


def run_report(result):
    """Assemble the pages of a run's report from its result objects.

    Parameters
    ----------
    result : cstrctl.workflow.RunResult

    Returns
    -------
    Report
    """
    report = Report("cstrctl run report")
    report.add("title", text_figure("cstrctl run report", _title_lines(result)), png=False)
    report.add("configuration", text_figure("Configuration", _config_lines(result.config)),
               png=False)
    if result.steady_state_map is not None:
        report.add("steady-state-map", result.steady_state_map.plot())
    if result.data is not None:
        fig = result.data.plot()
        fig.axes[0].set_title(f"Identification data (figure 2): {result.data.n_samples} "
                              f"samples, dt = {result.data.dt} s")
        report.add("data", fig)
    if result.identification:
        _identification_pages(report, result)
        _identification_tables(report, result)
    for scenario, runs in result.closed_loop.items():
        _closed_loop_pages(report, scenario, runs)
    if result.closed_loop:
        header, rows = _metrics_table(result)
        report.add("closed-loop-metrics", table_figure(
            "Closed-loop metrics", header, rows,
            notes="IAE and ISE over the whole run (Ts sum of |r - Cb| and (r - Cb)^2), "
                  "TV(u) = sum |u(k) - u(k-1)| from u(-1); overshoot and settling are the "
                  "worst over the setpoint segments; solve times per controller step."),
            png=False)
    return report


# ------------------------------------------------------------- notebook PDF reports
#: Debian/Ubuntu packages that give nbconvert's PDF export what it needs.
TEX_APT_PACKAGES = ("pandoc", "texlive-xetex", "texlive-fonts-recommended",
                    "texlive-plain-generic")

#: LaTeX packages of nbconvert's template checked with ``kpsewhich`` before converting.
_TEX_STYLES = ("adjustbox", "tcolorbox", "upquote", "eurosym", "ucs", "ulem", "soul",
               "fontspec", "unicode-math", "mathrsfs", "titling", "enumitem")


class TeXNotFoundError(FileNotFoundError):
    """The programs or LaTeX packages nbconvert's PDF export needs are missing."""


def check_tex():
    """Raise :class:`TeXNotFoundError` naming what is missing unless PDF export can work.

    Checks for ``xelatex`` and ``pandoc`` on the ``PATH`` and, with ``kpsewhich``, for the
    LaTeX packages of nbconvert's template.
    """
    import shutil

    missing = [prog for prog in ("xelatex", "pandoc") if shutil.which(prog) is None]
    if not missing and shutil.which("kpsewhich"):
        import subprocess

        for style in _TEX_STYLES:
            found = subprocess.run(["kpsewhich", f"{style}.sty"], capture_output=True,
                                   text=True, timeout=30).stdout.strip()
            if not found:
                missing.append(f"{style}.sty")
    if missing:
        raise TeXNotFoundError(
            "converting notebooks to PDF with nbconvert needs TeX, but "
            + ", ".join(missing) + " " + ("is" if len(missing) == 1 else "are")
            + " missing. Install them with:\n    sudo apt-get install -y "
            "--no-install-recommends " + " ".join(TEX_APT_PACKAGES)
            + "\n(other systems: pandoc from https://pandoc.org and a TeX distribution with "
            "xelatex, e.g. TeX Live or MiKTeX).")


def notebook_pdfs(notebook_dir="notebooks", out_dir="reports", *, timeout=600, names=None,
                  progress=False):
    """Execute each notebook and convert it to PDF with ``jupyter nbconvert --to pdf``.

    Parameters
    ----------
    notebook_dir : str or os.PathLike, default='notebooks'
        Folder of ``*.ipynb`` files (run in name order, i.e. stage order).
    out_dir : str or os.PathLike, default='reports'
        Folder of the PDFs (created if missing); ``NN_name.ipynb`` -> ``NN_name.pdf``.
    timeout : int, default=600
        Per-cell execution timeout (s).
    names : list of str, optional
        Only these notebooks (file names, with or without ``.ipynb``).
    progress : bool, default=False
        Show a progress bar.

    Returns
    -------
    list of str
        The PDFs written.

    Raises
    ------
    TeXNotFoundError
        Before any work, if xelatex, pandoc or nbconvert's LaTeX packages are missing.
    FileNotFoundError
        If the folder or a named notebook does not exist.
    RuntimeError
        If executing or converting a notebook fails (nbconvert's output is included).
    """
    import glob
    import subprocess
    import sys

    from tqdm.auto import tqdm

    notebook_dir = os.path.abspath(os.fspath(notebook_dir))
    out_dir = os.path.abspath(os.fspath(out_dir))
    if not os.path.isdir(notebook_dir):
        raise FileNotFoundError(f"`notebook_dir` must be a folder of notebooks; "
                                f"{notebook_dir!r} does not exist.")
    paths = sorted(glob.glob(os.path.join(notebook_dir, "*.ipynb")))
    if names:
        wanted = {n.removesuffix(".ipynb") for n in names}
        unknown = wanted - {os.path.basename(p).removesuffix(".ipynb") for p in paths}
        if unknown:
            raise FileNotFoundError(f"no notebook named {sorted(unknown)} in {notebook_dir!r}.")
        paths = [p for p in paths if os.path.basename(p).removesuffix(".ipynb") in wanted]
    if not paths:
        raise FileNotFoundError(f"no notebooks (*.ipynb) in {notebook_dir!r}.")
    check_tex()
    os.makedirs(out_dir, exist_ok=True)
    written = []
    for path in tqdm(paths, disable=not progress, desc="notebooks", unit="notebook"):
        cmd = [sys.executable, "-m", "nbconvert", "--to", "pdf", "--execute",
               f"--ExecutePreprocessor.timeout={int(timeout)}",
               "--ExecutePreprocessor.kernel_name=python3", "--output-dir", out_dir, path]
        done = subprocess.run(cmd, capture_output=True, text=True,
                              cwd=os.path.dirname(os.path.abspath(path)))
        pdf = os.path.join(out_dir, os.path.basename(path).removesuffix(".ipynb") + ".pdf")
        if done.returncode != 0 or not os.path.isfile(pdf):
            tail = "\n".join((done.stderr or done.stdout).strip().splitlines()[-25:])
            raise RuntimeError(f"`jupyter nbconvert --to pdf --execute {path}` failed "
                               f"(exit {done.returncode}):\n{tail}")
        written.append(pdf)
    return written
