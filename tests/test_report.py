"""Tests of the report's pages: one page size, wrapped text, per-column number formats,
the settling and reachable-offset columns, the sweep page and the units on the axes."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
from types import SimpleNamespace

import matplotlib.pyplot as plt
import numpy as np
import pytest

from cstrctl import reports
from cstrctl.narx import SweepResult
from cstrctl.plant import CSTR, SteadyStateMap
from cstrctl.plotting.closed_loop import plot_closed_loop
from cstrctl.reports._pages import _CHAR_EM, PAGE_SIZE, _fmt

A4_PT = (841.68, 595.44)  # A4 landscape, as pdfinfo prints it


@pytest.fixture(autouse=True)
def _agg():
    plt.switch_backend("Agg")  # no display needed


def pdf_page_sizes(path):
    """Every page's size in pt, from pdfinfo."""
    info = subprocess.run(["pdfinfo", "-f", "1", "-l", "9999", str(path)],
                          capture_output=True, text=True, check=True).stdout
    sizes = []
    for line in info.splitlines():
        if line.startswith("Page") and "size:" in line:
            w, _, h = line.split("size:")[1].split()[:3]
            sizes.append((float(w), float(h)))
    return sizes


# ------------------------------------------------------------------- page size
def _figures():
    """Figures made at other sizes than the page's, with and without a layout engine."""
    def small():
        fig, ax = plt.subplots(figsize=(8, 4.5))
        ax.plot([0, 1], [0, 1])
        ax.set_xlabel("time (s)")
        fig.tight_layout()
        return fig

    def constrained():
        fig, ax = plt.subplots(figsize=(9, 5.5), layout="constrained")
        ax.plot([0, 1])
        return fig

    return {"small": small, "constrained": constrained,
            "map": SteadyStateMap.from_plant(CSTR(), n_points=60).plot,
            "text": lambda: reports.text_figure("t", ["x" * 400] * 10),
            "table": lambda: reports.table_figure("t", ["a", "b"], [[1.0, 2.0]])}


@pytest.mark.skipif(shutil.which("pdfinfo") is None, reason="needs pdfinfo (poppler)")
def test_every_page_is_a4_whatever_size_its_figure_was_made_at(tmp_path):
    report = reports.Report("sizes")
    for name, make in _figures().items():
        report.add(name, make)
    written = report.write(tmp_path)
    sizes = pdf_page_sizes(written["pdf"])
    assert len(sizes) == len(_figures())
    for w, h in sizes:
        assert (w, h) == pytest.approx(A4_PT, abs=0.5)


def test_pages_are_made_at_the_page_size(tmp_path):
    """Without pdfinfo: the PNG of each page has the page's aspect ratio."""
    report = reports.Report("sizes")
    for name, make in _figures().items():
        report.add(name, make)
    written = report.write(tmp_path, dpi=20)
    for path in written["pngs"]:
        image = plt.imread(path)
        assert image.shape[1] / image.shape[0] == pytest.approx(PAGE_SIZE[0] / PAGE_SIZE[1],
                                                                rel=0.02)


# ------------------------------------------------------------------ wrapped text
@pytest.mark.parametrize("n_lines, length", [(5, 300), (40, 120), (150, 60), (100, 90)])
def test_long_lines_wrap_inside_their_column(n_lines, length):
    lines = [f"  key{i} = " + "['steps', 'falling-branch', " * (length // 28) for i in
             range(n_lines)]
    size, columns = reports.layout_text(lines, fontsize=9)
    chars = int(((0.9 / len(columns)) - 0.01) * PAGE_SIZE[0] * 72 / (_CHAR_EM * size))
    drawn = [text for column in columns for text, _ in column]
    assert all(len(text) <= chars for text in drawn)
    # nothing is lost: every word of the input is on the page, in order
    assert " ".join(" ".join(drawn).split()) == " ".join(" ".join(lines).split())
    assert len(columns) <= 3 and 5 <= size <= 9


def test_text_beyond_a_page_says_how_much_is_not_shown():
    lines = [f"line {i} " + "x" * 80 for i in range(2000)]
    _, columns = reports.layout_text(lines, fontsize=9)
    drawn = [text for column in columns for text, _ in column]
    assert len(columns) == 3
    assert drawn[-1].startswith("... ") and drawn[-1].endswith(" more lines not shown")
    assert int(drawn[-1].split()[1]) + len(drawn) - 1 >= 2000


@pytest.mark.parametrize("n_paragraphs, words, seed", [(12, 200, 0), (20, 120, 1),
                                                        (30, 80, 2), (16, 150, 3)])
def test_a_column_break_never_splits_a_paragraph_or_orphans_a_heading(n_paragraphs,
                                                                      words, seed):
    rng = np.random.default_rng(seed)
    lines = []
    for i in range(n_paragraphs):
        if i % 4 == 0:
            lines.append((f"Heading {i}", True))
        n = int(rng.integers(words // 2, words))
        lines.append(f"- paragraph{i} " + " ".join(f"w{i}.{k}" for k in range(n)))
        if i % 4 == 3:
            lines.append("")
    _, columns = reports.layout_text(lines, fontsize=9)
    assert len(columns) >= 2  # the case is one where a break happens
    for column in columns:
        first, last = column[0], column[-1]
        assert not first[0].startswith(" ") and first[0]  # starts a paragraph or heading
        assert not last[1]  # no heading left alone at a column's foot
    drawn = [text for column in columns for text, _ in column]
    assert " ".join(" ".join(drawn).split()) == " ".join(
        " ".join(t if isinstance(t, str) else t[0] for t in lines).split())


@pytest.mark.parametrize("n_lines", [3, 15, 30])
def test_a_percent_sign_stays_on_the_line_of_its_number(n_lines):
    lines = [f"- case {i}: " + " ".join(f"{k} % and {k + 1} %" for k in range(i % 7, 30))
             for i in range(n_lines)]
    _, columns = reports.layout_text(lines, fontsize=9)
    drawn = [text for column in columns for text, _ in column]
    assert not any(text.lstrip().startswith("%") for text in drawn)
    assert "\u00a0" not in "".join(drawn)
    assert " ".join(" ".join(drawn).split()) == " ".join(" ".join(lines).split())


def test_a_paragraph_longer_than_a_column_goes_on_in_the_next():
    lines = ["- " + " ".join(f"word{k}" for k in range(3000))]
    _, columns = reports.layout_text(lines, fontsize=9)
    drawn = [text for column in columns for text, _ in column]
    assert len(columns) >= 2
    assert " ".join(" ".join(drawn).split()).split()[-1] in ("word2999", "shown")


def test_a_long_config_value_wraps_on_the_page():
    fig = reports.text_figure("Configuration", ["[scenarios]", "  names = " + repr(
        ("matlab-demo", "steps", "disturbance", "near-peak", "falling-branch") * 6)])
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    right = max(t.get_window_extent(renderer).x1 for t in fig.texts)
    assert right <= fig.bbox.width * 0.97  # no text past the page's right edge
    plt.close(fig)


def test_headings_are_bold():
    fig = reports.text_figure("t", [("Heading", True), "body"])
    weights = {t.get_text(): t.get_fontweight() for t in fig.texts}
    assert weights["Heading"] == "bold" and weights["body"] == "normal"
    plt.close(fig)


# ------------------------------------------------------------------ number formats
@pytest.mark.parametrize("column, expected", [
    ([6.288e-4, 0.00777, 0.05], ["0.00063", "0.00777", "0.05000"]),
    ([47.44, 0.504, 0.077], ["47.440", "0.504", "0.077"]),
    ([2.67, 7.1e-6, 0.0], ["2.6700", "<0.0001", "0.0000"]),
    ([2.67, 6e-5, 0.0], ["2.6700", "0.0001", "0.0000"]),
    ([43.7362, 0.0042], ["43.736", "0.004"]),
    ([1.5e6, 3.0], ["1.500e+06", "3.000e+00"]),
    ([float("inf"), 14.6, float("nan")], ["never", "14.60", "-"]),
    ([-0.25, 0.5], ["-0.2500", "0.5000"]),
])
def test_numbers_of_a_column_share_one_format(column, expected):
    rows = [["x", v, 3] for v in column]
    formats = reports.column_formats(rows)
    assert [formats[1](row[1]) for row in rows] == expected
    assert [formats[2](row[2]) for row in rows] == ["3"] * len(column)
    assert formats[0]("x") == "x"
    decimals = {len(s.split(".")[1]) for s in expected if "." in s and "e" not in s
                and not s.startswith("<")}
    assert len(decimals) <= 1


def test_a_table_page_uses_the_column_formats():
    fig = reports.table_figure("t", ["a", "b"], [[6.288e-4, 1], [0.00777, 2]])
    texts = {t.get_text() for t in fig.axes[0].tables[0].get_celld().values()
             for t in [t.get_text()]}
    assert {"0.000629", "0.007770"} <= texts and "6.288e-04" not in texts
    plt.close(fig)


@pytest.mark.parametrize("n_rows", [3, 25, 60])
def test_every_cell_text_fits_inside_its_cell(n_rows):
    header = ["model", "structure", "correlation tests\nnoise-free", "NRMSE\n1-step"]
    rows = [["control", "24-7-1, na=2 nb=2 nk=0 + 20 block means, k_step loss",
             "2 pass, 1 FAIL, 4 insufficient data of 7; N 748", 0.1 * (i + 1)]
            for i in range(n_rows)]
    fig = reports.table_figure("t", header, rows, col_widths=[1, 1, 1, 1])
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for cell in fig.axes[0].tables[0].get_celld().values():
        box, text = cell.get_window_extent(renderer), cell.get_text()
        extent = text.get_window_extent(renderer)
        assert box.x0 - 0.5 <= extent.x0 and extent.x1 <= box.x1 + 0.5, text.get_text()
        assert box.y0 - 0.5 <= extent.y0 and extent.y1 <= box.y1 + 0.5, text.get_text()
    plt.close(fig)


def test_single_values_still_format_alone():
    assert _fmt(math.inf) == "never" and _fmt(1.5e-6) == "1.500e-06"


# ------------------------------------------------------------------- the figures
def test_the_gain_is_signed_on_a_linear_axis_without_kinks():
    fig = SteadyStateMap.from_plant(CSTR(), n_points=200).plot()
    axg = fig.axes[-1]
    assert axg.get_yscale() == "linear"
    line = axg.get_lines()[0]
    gain = np.asarray(line.get_ydata())
    assert gain.min() < 0 < gain.max()  # signed: both sides of the peak
    low, high = axg.get_ylim()
    assert low < -1.0 and high < 20  # the operating range, not the 112 at w1 = 0.05
    assert any("off the axis" in t.get_text() for t in axg.texts)
    assert "mol s/l" in axg.get_ylabel()
    plt.close(fig)


def test_every_closed_loop_axis_has_a_unit():
    t = np.arange(10) * 0.2
    res = SimpleNamespace(t=t, y=np.ones(10), y_measured=np.ones(10), u=np.ones(10),
                          r=np.ones(10), h=np.ones(10), u_bounds=(0.0, 4.0), scenario="s",
                          controller="c")
    fig = plot_closed_loop(res)
    labels = [ax.get_ylabel() for ax in fig.axes] + [fig.axes[-1].get_xlabel()]
    assert all("(" in label and ")" in label for label in labels), labels
    assert "model units" not in " ".join(labels)
    plt.close(fig)


# ------------------------------------------------------- settling, offsets, the sweep
def _metrics(**changes):
    base = dict(iae=1.0, iae_reachable=0.75, ise=0.1, tv_u=2.0, max_overshoot=1.0,
                segments=[None] * 5,
                n_unreachable=1, max_settling_time_reachable=12.4, n_unsettled_reachable=0,
                max_abs_offset_reachable=0.003, u_min=0.0, u_max=4.0, n_failed=0,
                solve_ms_median=0.2, solve_ms_p95=0.4)
    return SimpleNamespace(**{**base, **changes})


@pytest.mark.parametrize("changes, settling, unsettled", [
    ({}, "12.40", "0 of 4"),
    ({"max_settling_time_reachable": math.inf, "n_unsettled_reachable": 2}, "never",
     "2 of 4"),
    ({"n_unreachable": 5, "max_settling_time_reachable": math.nan}, "-", "0 of 0"),
])
def test_an_unsettled_loop_never_shows_a_small_settling_time(changes, settling, unsettled):
    runs = {"s": {"pi": SimpleNamespace(metrics=lambda: _metrics(**changes)),
                  "lmpc": SimpleNamespace(metrics=lambda: _metrics(
                      max_settling_time_reachable=3.0))}}
    rows = reports._metrics_rows(runs)
    header = reports.METRICS_HEADER
    formats = reports.column_formats(rows)
    cells = dict(zip(header, (f(v) for f, v in zip(formats, rows[0], strict=True)),
                     strict=True))
    assert cells["max settling\ntime (s)*"] == settling
    assert cells["unsettled\nsegments*"] == unsettled
    assert cells["max |offset|\n(mol/l)*"] == "0.003000"
    assert cells["IAE"] == "1.000" and cells["IAE at\nreachable*"] == "0.7500"
    assert cells["unreach-\nable"] == f"{changes.get('n_unreachable', 1)} of 5"
    assert cells["failed\nsteps"] == "0"


def _sweep(best_size, sizes=(3, 5, 7, 10)):
    rows = tuple({"n_output_lags": 2, "n_input_lags": 2, "hidden_layer_size": n,
                  "n_params": 7 * n, "fit_time": 1.0, "train_one_step": 0.01,
                  "val_one_step": 0.01 * (1 + 0.01 * abs(n - best_size)),
                  "val_k_step": 0.05, "val_free_run": 0.5, "k": 7} for n in sizes)
    return SweepResult(rows=rows)


def _sweep_title(sweep):
    models = {"paper": SimpleNamespace(hidden_layer_size=7, n_network_inputs=4),
              "control": SimpleNamespace(hidden_layer_size=5, n_network_inputs=24)}
    fig = reports._sweep_figure(sweep, SimpleNamespace(models=models))
    title = " ".join(fig.axes[0].get_title().split())
    plt.close(fig)
    return title


@pytest.mark.parametrize("best, expected", [
    (10, "Lowest validation one-step NRMSE: 10 hidden units"),
    (7, "That is the paper's size, 7: the sweep confirms it."),
    (3, "Lowest validation one-step NRMSE: 3 hidden units"),
])
def test_the_sweep_page_says_which_size_each_model_uses_and_why(best, expected):
    title = _sweep_title(_sweep(best))
    assert expected in title
    assert "Used: paper: 7 (4-7-1; the paper's Table 2" in title
    assert "control: 5 (24-5-1; the NNMPC's model" in title
    if best != 7:
        assert f"At the paper's 7 units it is 0.0{1 + 0.01 * abs(7 - best):.4g}"[:30] \
            in title
        assert "so the paper's size is kept" in title


def test_a_sweep_far_ahead_of_the_paper_says_the_sizes_stay_configured():
    sweep = _sweep(10)
    rows = [dict(r, val_one_step=0.005 if r["hidden_layer_size"] == 10 else 0.01)
            for r in sweep.rows]
    title = _sweep_title(type(sweep)(rows=tuple(rows)))
    assert "100 % higher: more than 5 %, yet the models keep their configured sizes" in title


@pytest.mark.parametrize("name, stem", [
    ("steps", "steps"), ("mismatch k1 x1.1", "mismatch-k1-x1.1"),
    ("mismatch k1 x1.1 Cb1 x0.95", "mismatch-k1-x1.1-Cb1-x0.95"), ("ramp/down", "ramp-down"),
    ("  odd  name!? ", "odd-name"), ("ünïcode", "n-code"), ("***", "unnamed")])
def test_a_scenario_name_becomes_a_figure_name_without_spaces_or_slashes(name, stem):
    from cstrctl.reports import _file_stem

    assert _file_stem(name) == stem
    assert re.fullmatch(r"[A-Za-z0-9._-]+", _file_stem(name))
