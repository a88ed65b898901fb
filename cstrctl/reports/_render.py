"""Drawing a report's pages: each figure once for its PNG and once for the PDF, in parts.

:func:`render_pages` draws pages into one PDF (matplotlib's ``PdfPages``) and their PNG
files; :func:`render_parallel` deals the pages to parts of about equal cost
(:func:`split_pages`), draws each part on a process (this one when pyplot's backend is
Agg, and loky workers) into a PDF of its own and merges the pages in the report's order
into one PDF (pypdf), written atomically.

Where a page's time goes (profiled on the run report): matplotlib's text layout and tick
labels, not the number of samples drawn. A page with a layout engine
(constrained layout) used to be laid out and drawn three times by ``savefig`` (a dry draw
for the layout, the PDF, then the PNG's draw): here the PNG's Agg draw lays it out, the
PNG is written from that canvas's pixels (fast zlib level), and the PDF is drawn once
with the layout kept. Axes titles are placed at a fixed height (:data:`_TITLE_Y`, where
matplotlib's automatic placement puts them on these pages), and long traces are drawn
from the points that show them (``cstrctl/plotting/_display.py``).
"""

from __future__ import annotations

import logging
import os
import time
import uuid
import warnings

import numpy as np
from pypdf import PdfReader, PdfWriter

from cstrctl._parallel import run_tasks
from cstrctl.data import atomic_write

__all__ = ["page_rc", "render_pages", "render_parallel", "split_pages", "write_png"]

#: One DEBUG record per part drawn on a worker, ``task report part ...: WALL s, CPU s CPU``
#: (``benchmarks/bench_run.py`` prints them with the stages' tasks).
_log = logging.getLogger("cstrctl.reports")

#: zlib level of the PNG files: 1 writes them about 3x faster than PIL's default 6, for
#: files about 7 % larger.
PNG_COMPRESS_LEVEL = 1

#: Relative drawing cost of a page with a PNG file (drawn twice) to one without.
_PNG_COST = 1.7

#: Where the titles of a page's axes go when ``axes.titley`` is unset (None): at the top
#: of the axes (plus ``axes.titlepad``), where matplotlib's automatic placement puts them
#: on axes without x tick labels on top, as on every page of the reports. Automatic
#: placement measures every sibling axes at each draw and layout pass (about 5 % of a
#: six-axes page's drawing); set, the pages come out the same, pixel for pixel.
_TITLE_Y = 1.0


def write_png(fig, path, *, dpi=110):
    """Draw `fig` with Agg at `dpi` and save its pixels as a PNG file at `path`.

    A figure with a layout engine is laid out by this draw; the layout is kept for a
    later draw of the same figure (the PDF page).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or os.PathLike
        The file to write (atomically: :func:`cstrctl.data.atomic_write`).
    dpi : float, default=110
        Resolution.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # matplotlib: only drawing
    from matplotlib.image import imsave

    canvas = fig.canvas if isinstance(fig.canvas, FigureCanvasAgg) else FigureCanvasAgg(fig)
    fig.set_dpi(dpi)
    canvas.draw()
    pixels = np.asarray(canvas.buffer_rgba())
    with atomic_write(path) as fh:
        imsave(fh, pixels, format="png", pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})


def page_rc():
    """The rcParams under which a page's figure is made.

    Returns
    -------
    dict
        ``{"axes.titley": _TITLE_Y}`` unless rcParams set ``axes.titley``, else empty.
    """
    import matplotlib  # matplotlib only when drawing

    return {"axes.titley": _TITLE_Y} if matplotlib.rcParams["axes.titley"] is None else {}


def _keep_layout(fig, laid_out):
    """Lay `fig` out (if a layout engine would and `laid_out` is false: no draw has laid it
    out yet) and keep that layout: no engine after."""
    import matplotlib  # matplotlib only when drawing

    if not laid_out and fig.get_layout_engine() is not None:
        fig.draw_without_rendering()
    with matplotlib.rc_context({"figure.autolayout": False,
                                "figure.constrained_layout.use": False}):
        fig.set_layout_engine(None)  # None, not 'none': savefig then skips its dry draw


def render_pages(pages, pdf, folder, *, dpi, to_page_size):
    """Draw `pages` into the open ``PdfPages`` `pdf` and their PNG files into `folder`.

    Every figure is closed as soon as its page is written. A page's factory runs under
    :func:`page_rc` (the same pages, drawn faster).

    Parameters
    ----------
    pages : list of tuple
        ``(name, figure or factory, png)`` in order.
    pdf : matplotlib.backends.backend_pdf.PdfPages
        The PDF to append to.
    folder : str
        Folder of the PNG files (``name.png``).
    dpi : float
        Resolution of the PNG files.
    to_page_size : callable
        ``fig -> None`` giving a figure the page's size.

    Returns
    -------
    list of str
        The PNG files written.
    """
    import matplotlib  # matplotlib only when drawing
    import matplotlib.pyplot as plt

    rc = page_rc()
    pngs = []
    for name, page, png in pages:
        with matplotlib.rc_context(rc):  # while the page's axes are made
            fig = page() if callable(page) else page
        try:
            to_page_size(fig)
            if png:
                path = os.path.join(folder, f"{name}.png")
                write_png(fig, path, dpi=dpi)
                pngs.append(path)
            _keep_layout(fig, laid_out=png)
            pdf.savefig(fig)
        finally:
            plt.close(fig)
    return pngs


def split_pages(pages, n_parts):
    """Deal `pages` to at most `n_parts` parts of about equal drawing cost.

    Each page in turn goes to the part with the least cost so far (the first of equals),
    so neighbouring pages, which tend to be of one kind (the validation figures, the
    closed loops), alternate between the parts. A page with a PNG file counts
    :data:`_PNG_COST` times one without. No part is empty.

    Parameters
    ----------
    pages : list of tuple
        ``(name, figure or factory, png)``.
    n_parts : int
        Largest number of parts.

    Returns
    -------
    list of list of int
        Each part's page indices, increasing; together every index once.
    """
    parts = [[] for _ in range(min(n_parts, len(pages)))]
    costs = [0.0] * len(parts)
    for i, (_, _, png) in enumerate(pages):
        j = costs.index(min(costs))
        parts[j].append(i)
        costs[j] += _PNG_COST if png else 1.0
    return parts


def _rc_changes():
    """The parent's rcParams that differ from matplotlib's defaults (not the backend)."""
    import matplotlib  # matplotlib only when drawing

    defaults = matplotlib.rcParamsDefault
    with warnings.catch_warnings():  # reading deprecated keys warns
        warnings.simplefilter("ignore")
        return {key: value for key, value in matplotlib.rcParams.items()
                if not key.startswith("backend") and key in defaults
                and _differs(value, defaults[key])}


def _differs(a, b):
    try:
        return bool(a != b)
    except ValueError:  # arrays
        return not np.array_equal(a, b)


def _render_part(pages, pdf_path, folder, dpi, metadata, to_page_size, rc):
    """One worker's part: its pages into the PDF `pdf_path`, their PNGs into `folder`;
    returns the PNG files, the wall and the CPU seconds."""
    import matplotlib  # matplotlib only when drawing
    import matplotlib.pyplot as plt
    from matplotlib.backends.backend_pdf import PdfPages

    wall, cpu = time.perf_counter(), time.process_time()
    if not _draws_with_agg():
        plt.switch_backend("agg")  # a worker draws off screen, whatever its environment says
    with matplotlib.rc_context(rc), PdfPages(pdf_path, metadata=metadata) as pdf:
        pngs = render_pages(pages, pdf, folder, dpi=dpi, to_page_size=to_page_size)
    return pngs, time.perf_counter() - wall, time.process_time() - cpu


def _draws_with_agg():
    """Whether pyplot's backend is already Agg (chosen, not to be chosen on first use)."""
    import matplotlib  # matplotlib only when drawing

    try:
        backend = matplotlib.get_backend(auto_select=False)
    except TypeError:  # matplotlib < 3.10: no way to ask without choosing
        return False
    return backend is not None and backend.lower() == "agg"


def render_parallel(pages, parts, pdf_path, folder, *, dpi, metadata, to_page_size):
    """Draw each part on a process and merge their pages in order into `pdf_path`.

    This process draws a part itself when its pyplot backend is already Agg (as in
    ``cstrctl run``; :func:`cstrctl._parallel.run_tasks`), saving a worker's start and
    its imports; with another backend (a notebook's, a desktop's) every part goes to a
    worker, so that this process's figures and backend stay as they are.

    Parameters
    ----------
    pages : list of tuple
        ``(name, figure or factory, png)`` in order.
    parts : list of list of int
        Each worker's page indices (:func:`split_pages`).
    pdf_path : str
        The merged PDF, written atomically (nothing half-written on an error).
    folder : str
        Folder of the PNG files and of the parts' temporary PDFs (removed after).
    dpi : float
        Resolution of the PNG files.
    metadata : dict
        The PDF's metadata (``Title``, ``Creator``, ...), also in every part.
    to_page_size : callable
        ``fig -> None`` giving a figure the page's size.

    Returns
    -------
    tuple
        ``(pngs, n_pages)``: the PNG files written, in page order, and the merged PDF's
        page count.
    """
    paths = [os.path.join(folder, f".part-{i}-{uuid.uuid4().hex}.pdf")
             for i in range(len(parts))]
    rc = _rc_changes()
    try:
        tasks = [(_render_part, ([pages[i] for i in part], path, folder, dpi, metadata,
                                 to_page_size, rc))
                 for part, path in zip(parts, paths, strict=True)]
        out = run_tasks(tasks, len(parts), here=_draws_with_agg())
        for i, (part, (_, wall, cpu)) in enumerate(zip(parts, out, strict=True)):
            _log.debug("task %s: %.2f s, %.2f s CPU",
                       f"report part {i + 1} ({len(part)} pages)", wall, cpu)
        readers = [PdfReader(path) for path in paths]
        where = {i: (j, k) for j, part in enumerate(parts) for k, i in enumerate(part)}
        writer = PdfWriter()
        for i in range(len(pages)):  # the pages in the report's order
            j, k = where[i]
            writer.add_page(readers[j].pages[k])
        # every part has the report's metadata (with matplotlib's Producer, CreationDate)
        writer.add_metadata(dict(readers[0].metadata or {}))
        with atomic_write(pdf_path) as fh:
            writer.write(fh)
        n_pages = len(writer.pages)
    finally:
        for path in paths:
            if os.path.exists(path):
                os.unlink(path)
    png_of = {os.path.basename(png): png for pngs, _, _ in out for png in pngs}
    return [png_of[f"{name}.png"] for name, _, png in pages if png], n_pages
