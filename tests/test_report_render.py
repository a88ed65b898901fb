"""Drawing a report on worker processes gives the report of one process.

:meth:`Report.write` with ``n_workers > 1`` deals the pages to parts drawn on loky workers
and merges their pages in the report's order (cstrctl/reports/_render.py). Against one
process: the same pages in the same order (each page's text), sizes and metadata, the
same PNG files pixel for pixel (with this process drawing a part or not), the parent's
rcParams on the workers, and nothing half-written when a page fails. The dealing of pages
to parts is checked on its own for several page lists.
"""

from __future__ import annotations

import functools
import os

import matplotlib
import matplotlib.pyplot as plt
import numpy as np
import pytest
from pypdf import PdfReader

from cstrctl import reports
from cstrctl.reports import _render
from cstrctl.reports._render import _PNG_COST, split_pages


@pytest.fixture(autouse=True)
def _agg():
    plt.switch_backend("Agg")  # no display needed


def _line_page(i, n_points):
    fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
    t = np.linspace(0.0, 10.0, n_points)
    ax.plot(t, np.sin((i + 1) * t))
    ax.set_title(f"page {i} line")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("output $C_b$ (mol/l)")
    return fig


def _report(n_pages, seed):
    """A report of `n_pages` pages of three kinds, PNG files for some (chosen by `seed`)."""
    rng = np.random.default_rng(seed)
    report = reports.Report(f"test {n_pages} {seed}")
    for i in range(n_pages):
        kind = i % 3
        png = bool(rng.integers(2))
        if kind == 0:
            page = functools.partial(_line_page, i, 50 + 40 * i)
        elif kind == 1:
            page = functools.partial(reports.text_figure, f"page {i} text",
                                     [f"line {j}" for j in range(5 + i)])
        else:
            page = functools.partial(reports.table_figure, f"page {i} table", ["a", "b"],
                                     [[float(i), 0.5], [2.0, 1e-4]])
        report.add(f"p{i}", page, png=png)
    return report


def _pages_text(path):
    return [page.extract_text() for page in PdfReader(path).pages]


@pytest.mark.parametrize("parent_draws", [True, False])
@pytest.mark.parametrize("n_pages, seed", [(2, 0), (5, 1), (9, 2)])
def test_two_workers_write_the_report_of_one(tmp_path, n_pages, seed, parent_draws,
                                             monkeypatch):
    # with Agg this process draws a part; with another backend two workers draw them
    monkeypatch.setattr(_render, "_draws_with_agg", lambda: parent_draws)
    one, two = tmp_path / "one", tmp_path / "two"
    one.mkdir()
    two.mkdir()
    a = _report(n_pages, seed).write(one, metadata={"Subject": "s"}, dpi=40)
    b = _report(n_pages, seed).write(two, metadata={"Subject": "s"}, dpi=40, n_workers=2)
    assert a["n_pages"] == b["n_pages"] == n_pages
    text_a, text_b = _pages_text(a["pdf"]), _pages_text(b["pdf"])
    assert text_a == text_b  # same pages, same order
    assert [f"page {i}" in text for i, text in enumerate(text_b)] == [True] * n_pages
    meta_a, meta_b = PdfReader(a["pdf"]).metadata, PdfReader(b["pdf"]).metadata
    for key in ("/Title", "/Creator", "/Subject", "/Producer"):
        assert meta_a[key] == meta_b[key], key
    assert meta_b["/Title"] == f"test {n_pages} {seed}" and meta_b["/Subject"] == "s"
    sizes = {tuple(float(v) for v in page.mediabox[2:]) for page in PdfReader(b["pdf"]).pages}
    assert sizes == {tuple(float(v) for v in PdfReader(a["pdf"]).pages[0].mediabox[2:])}
    assert [os.path.basename(p) for p in a["pngs"]] == [os.path.basename(p) for p in b["pngs"]]
    for pa, pb in zip(a["pngs"], b["pngs"], strict=True):
        np.testing.assert_array_equal(plt.imread(pa), plt.imread(pb), err_msg=pa)
    assert sorted(os.listdir(two)) == sorted(os.listdir(one))  # no part files left


def test_the_workers_draw_with_the_parents_rcparams(tmp_path):
    def page():
        fig, ax = plt.subplots()
        ax.plot([0, 1, 0])
        return fig

    out = {}
    for n in (1, 2):
        report = reports.Report("rc")
        report.add("a", page)
        report.add("b", page)
        (tmp_path / str(n)).mkdir()
        with matplotlib.rc_context({"lines.linewidth": 6.0, "axes.facecolor": "0.8"}):
            out[n] = report.write(tmp_path / str(n), dpi=30, n_workers=n)["pngs"]
    for pa, pb in zip(out[1], out[2], strict=True):
        np.testing.assert_array_equal(plt.imread(pa), plt.imread(pb))
    default = reports.Report("rc")
    default.add("a", page)
    (tmp_path / "d").mkdir()
    plain = default.write(tmp_path / "d", dpi=30)["pngs"][0]
    assert not np.array_equal(plt.imread(plain), plt.imread(out[2][0]))


def _failing():
    raise ValueError("page failed on purpose")


@pytest.mark.parametrize("n_workers, failing_at", [(1, 0), (1, 2), (2, 0), (2, 3)])
def test_a_failing_page_leaves_no_pdf(tmp_path, n_workers, failing_at):
    report = _report(4, 0)
    report._pages[failing_at] = ("bad", _failing, False)
    with pytest.raises(ValueError, match="page failed on purpose"):
        report.write(tmp_path, n_workers=n_workers)
    left = os.listdir(tmp_path)
    assert not any(name.endswith(".pdf") for name in left), left  # no report, no part
    # the PNG files written are whole (a worker stopped on the error may leave the hidden
    # temporary file of the PNG it was writing: the workflow removes its folder)
    for name in left:
        if not name.startswith("."):
            assert plt.imread(tmp_path / name).shape[2] == 4, name


@pytest.mark.parametrize("value, error, match", [
    (0, ValueError, "`n_workers` must be an integer >= 1; got 0"),
    (65, ValueError, "`n_workers` must be an integer 1 <= n <= 64"),
    (1.5, TypeError, "`n_workers` must be an integer; got float"),
    (True, TypeError, "`n_workers` must be an integer; got bool"),
])
def test_n_workers_is_checked(tmp_path, value, error, match):
    with pytest.raises(error, match=match):
        _report(2, 0).write(tmp_path, n_workers=value)


@pytest.mark.parametrize("pngs, n_parts", [
    ([True] * 29 + [False] * 8, 2), ([False] * 37, 2), ([True, False] * 10, 3),
    ([True], 2), ([False, True, True, False, False], 2), ([True] * 5, 8), ([], 2),
    ([False] * 3 + [True] * 9 + [False] * 3 + [True] * 14 + [False] * 2, 2)])
def test_split_pages_deals_every_page_once_at_about_equal_cost(pngs, n_parts):
    pages = [(f"p{i}", None, png) for i, png in enumerate(pngs)]
    parts = split_pages(pages, n_parts)
    assert sorted(i for part in parts for i in part) == list(range(len(pages)))
    assert all(part == sorted(part) for part in parts)
    assert all(parts) and len(parts) == min(n_parts, len(pages))
    costs = [sum(_PNG_COST if pngs[i] else 1.0 for i in part) for part in parts]
    if costs:  # no part is more than one page's cost past another
        assert max(costs) - min(costs) <= _PNG_COST


def _titled_page(seen):
    """Four shared-x axes with titles (and a suptitle); records ``axes.titley``."""
    seen.append(matplotlib.rcParams["axes.titley"])
    fig, axes = plt.subplots(2, 2, sharex="col", figsize=(8, 5), layout="constrained")
    for k, ax in enumerate(axes.ravel()):
        ax.plot(np.arange(10.0), np.arange(10.0) ** (k + 1))
        ax.set_title(f"axes {k}: $C_b$", fontsize=9)
    fig.suptitle("titles")
    return fig


def test_pages_look_as_with_automatic_title_placement(tmp_path):
    from matplotlib.backends.backend_pdf import PdfPages

    seen = []
    with PdfPages(tmp_path / "r.pdf") as pdf:
        (drawn,) = _render.render_pages([("p", functools.partial(_titled_page, seen), True)],
                                        pdf, str(tmp_path), dpi=80,
                                        to_page_size=lambda fig: None)
    assert seen == [_render._TITLE_Y]  # the fixed place was in force
    auto = _titled_page(seen)  # matplotlib's automatic placement (rcParams unset)
    assert seen[-1] is None
    _render.write_png(auto, tmp_path / "auto.png", dpi=80)
    plt.close(auto)
    np.testing.assert_array_equal(plt.imread(drawn), plt.imread(tmp_path / "auto.png"))
