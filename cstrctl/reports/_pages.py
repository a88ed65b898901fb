"""The pages of a report: text and table pages and :class:`Report`.

A page is a matplotlib figure (or a function making one); :class:`Report` assembles them
in order and writes them with matplotlib's ``PdfPages``, each also as a PNG file, in this
process or on worker processes (``_render.py``).
"""

from __future__ import annotations

import functools
import math
import os
import textwrap
import warnings

from cstrctl._validate import check_int
from cstrctl.data import atomic_write
from cstrctl.reports._render import render_pages, render_parallel, split_pages

__all__ = ["PAGE_SIZE", "Report", "column_formats", "layout_text", "table_figure",
           "text_figure"]

#: Page size of text and table pages (inches, A4 landscape).
PAGE_SIZE = (11.69, 8.27)


#: Advance of one character of matplotlib's monospace font (DejaVu Sans Mono), in em.
_CHAR_EM = 0.61
#: Height of one text line, in units of the font size (matplotlib's linespacing 1.2 and
#: a margin).
_LINE_EM = 1.25
#: No-break space: glues a number to its unit while a line is wrapped.
_NBSP = "\u00a0"
#: Largest number of text columns on a page.
_MAX_COLUMNS = 3


def _fmt(value):
    """Format one value alone: numbers to 4 significant digits."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if math.isinf(value):
            return "never" if value > 0 else "-inf"
        if value != 0 and (abs(value) >= 1e5 or abs(value) < 1e-3):
            return f"{value:.3e}"
        return f"{value:.4g}"
    return str(value)


def _is_number(value):
    return isinstance(value, float) and math.isfinite(value)


def column_formats(rows):
    """One format per table column, so that the numbers of a column read alike.

    A column's finite floats share one fixed number of decimals: enough for 4 significant
    digits of its largest magnitude and 2 of its smallest, but at most 1 more than the
    first and at most 6; a non-zero value that would show as 0 is shown as ``<0.001``
    (at 3 decimals). A column whose largest magnitude is 1e5 or more is scientific.
    Ints, booleans, strings, NaN (``-``) and inf (``never``: a time that never came) are
    formatted alone (:func:`_fmt`).

    Parameters
    ----------
    rows : list of list
        The table's cells, row by row.

    Returns
    -------
    list of callable
        One ``cell -> str`` per column.
    """
    n_cols = max((len(row) for row in rows), default=0)
    formats = []
    for j in range(n_cols):
        values = [abs(row[j]) for row in rows if j < len(row) and _is_number(row[j])]
        nonzero = [v for v in values if v > 0]
        if not nonzero:
            formats.append(_fmt)
            continue
        largest, smallest = max(nonzero), min(nonzero)
        if largest >= 1e5:
            formats.append(lambda v: f"{v:.3e}" if _is_number(v) else _fmt(v))
            continue
        d_large = max(0, 3 - math.floor(math.log10(largest)))
        d_small = 1 - math.floor(math.log10(smallest))
        decimals = max(0, min(max(d_large, d_small), d_large + 1, 6))
        formats.append(functools.partial(_fixed, decimals=decimals))
    return formats


def _fixed(value, decimals):
    """`value` with `decimals` decimals; ``<0.001`` for a non-zero one that would read 0."""
    if not _is_number(value):
        return _fmt(value)
    text = f"{value:.{decimals}f}"
    if value != 0 and float(text) == 0:
        bound = f"{0.1 ** decimals:.{decimals}f}"
        return f">-{bound}" if value < 0 else f"<{bound}"
    return text


def _wrap(line, width):
    """Wrap one text line to `width` characters, continuation lines indented 4 more (2
    under a ``- `` bullet); a number and its ``%`` stay on one line."""
    if len(line) <= width:
        return [line]
    stripped = line.lstrip()
    indent = " " * (len(line) - len(stripped) + (2 if stripped.startswith("- ") else 4))
    glued = line.replace(" %", _NBSP + "%")  # textwrap does not break at a no-break space
    parts = textwrap.wrap(glued, width, subsequent_indent=indent, break_on_hyphens=False,
                          drop_whitespace=True) or [glued]
    return [part.replace(_NBSP, " ") for part in parts]


def layout_text(lines, *, fontsize, width=0.9, height=0.84, max_columns=_MAX_COLUMNS,
                min_fontsize=5.0):
    """Fit text lines on a page: wrap to the column width, shrink the font if needed.

    The fewest columns (up to `max_columns`) at the largest font size (from `fontsize`
    down to `min_fontsize` in steps of 0.5) that hold every wrapped line; no line runs
    past its column. Text that does not fit even so ends with a line saying how many
    lines are not shown.

    Parameters
    ----------
    lines : list of str or (str, bool)
        Text lines; a tuple marks a bold line (a heading).
    fontsize : float
        Largest font size (pt).
    width, height : float, default=0.9, 0.84
        The text area as fractions of :data:`PAGE_SIZE`.
    max_columns : int, default=3
    min_fontsize : float, default=5.0

    Returns
    -------
    tuple
        ``(fontsize, columns)``: ``columns`` a list of lists of ``(text, bold)``.
    """
    items = [line if isinstance(line, tuple) else (line, False) for line in lines]
    size = float(fontsize)
    while True:
        for n_cols in range(1, max_columns + 1):
            col_pt = (width / n_cols - 0.01) * PAGE_SIZE[0] * 72
            chars = max(20, int(col_pt / (_CHAR_EM * size)))
            per_col = int(height * PAGE_SIZE[1] * 72 / (_LINE_EM * size))
            wrapped = [(part, bold) for text, bold in items for part in _wrap(text, chars)]
            columns = _fill_columns(wrapped, per_col)
            fits = len(columns) <= n_cols
            if fits or (n_cols == max_columns and size <= min_fontsize):
                if not fits:  # more than a page: say so, never drop lines silently
                    n_shown = per_col * n_cols - 1
                    more = f"... {len(wrapped) - n_shown} more lines not shown"
                    wrapped = [*wrapped[:n_shown], (more, False)]
                    columns = [wrapped[i:i + per_col]
                               for i in range(0, len(wrapped), per_col)]
                return size, columns or [[]]
        size -= 0.5


def _paragraphs(wrapped):
    """Group wrapped lines into the units a column break must not split: a line that
    does not start with a space and its indented continuations; a heading (bold) stays
    with the paragraph after it; a blank line ends the paragraph before it."""
    groups = []
    for line in wrapped:
        text = line[0]
        starts = bool(text) and not text.startswith(" ")
        after_heading = bool(groups) and groups[-1][-1][1]
        if not groups or (starts and not after_heading):
            groups.append([line])
        else:
            groups[-1].append(line)
    return groups


def _fill_columns(wrapped, per_col):
    """Columns of at most `per_col` lines, each break between two paragraphs
    (:func:`_paragraphs`) unless a paragraph is longer than a column; blank lines at
    the top of a column are dropped."""
    columns = [[]]
    for group in _paragraphs(wrapped):
        if columns[-1] and len(columns[-1]) + len(group) > per_col >= len(group):
            columns.append([])  # the paragraph starts the next column
        for line in group:
            if len(columns[-1]) == per_col:
                columns.append([])  # longer than a column: it goes on in the next
            if columns[-1] or line[0]:  # no blank line at a column's top
                columns[-1].append(line)
    return [c for c in columns if c] or [[]]


def text_figure(title, lines, *, fontsize=9):
    """A page of monospaced text (title page, configuration listing, findings).

    Long lines wrap at their column's edge (continuations indented); long listings are
    split over up to three columns and the font shrinks until every line fits
    (:func:`layout_text`).

    Parameters
    ----------
    title : str
        Page title.
    lines : list of str or (str, bool)
        Text lines; a ``(text, True)`` tuple is drawn bold (a heading).
    fontsize : float, default=9
        Largest font size.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    fig = plt.figure(figsize=PAGE_SIZE)
    fig.text(0.05, 0.95, title, fontsize=16, weight="bold", va="top")
    size, columns = layout_text(lines, fontsize=fontsize)
    step = _LINE_EM * size / 72 / PAGE_SIZE[1]
    for i, column in enumerate(columns):
        x = 0.05 + i * 0.9 / len(columns)
        for j, (text, bold) in enumerate(column):
            if text:
                fig.text(x, 0.89 - j * step, text, family="monospace", fontsize=size,
                         va="top", weight="bold" if bold else "normal")
    return fig


def table_figure(title, header, rows, *, notes=None, col_widths=None):
    """A page with one table.

    Parameters
    ----------
    title : str
    header : list of str
        Column names.
    rows : list of list
        Cells; the floats of a column share one format (:func:`column_formats`).
    notes : str, optional
        A paragraph below the table (definitions, units).
    col_widths : list of float, optional
        Smallest relative column widths; every column is at least as wide as its longest
        text, and the font (at most 9 pt) shrinks until the table fits the page.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt  # matplotlib only when drawing

    fig = plt.figure(figsize=PAGE_SIZE)
    fig.text(0.05, 0.95, title, fontsize=15, weight="bold", va="top")
    box = (0.04, 0.14, 0.92, 0.76)
    ax = fig.add_axes(box)
    ax.axis("off")
    formats = column_formats(rows)
    cells = [[fmt(v) for fmt, v in zip(formats, row, strict=False)] for row in rows] \
        or [["-"] * len(header)]
    widths, size = _table_layout(header, cells, col_widths, box)
    header_lines = max(h.count("\n") + 1 for h in header)
    row_height = _ROW_EM * size / (box[3] * PAGE_SIZE[1] * 72)
    table = ax.table(cellText=cells, colLabels=list(header), loc="upper center",
                     cellLoc="center", colWidths=widths)
    table.auto_set_font_size(False)
    table.set_fontsize(size)
    for (row, _), cell in table.get_celld().items():
        cell.set_height(row_height * (0.6 + 0.6 * header_lines if row == 0 else 1.0))
        if row == 0:
            cell.set_text_props(weight="bold")
            cell.set_facecolor("0.9")
    if notes:  # wrapped here: matplotlib's own wrapping runs to the page's edge
        fig.text(0.05, 0.04, textwrap.fill(notes, 175), fontsize=8, va="bottom")
    return fig


#: Mean character width of a table's text (DejaVu Sans: digits 0.64 em, letters less), in em.
_TABLE_CHAR_EM = 0.56
#: Height of a table row, in units of the font size.
_ROW_EM = 2.0


def _table_layout(header, cells, col_widths, box):
    """Column widths (fractions of the table) that hold each column's longest text, and the
    largest font size (at most 9 pt, at least 5) at which every column and row fits."""
    chars = []
    for j, head in enumerate(header):
        texts = [*head.split("\n")] + [row[j] for row in cells if j < len(row)]
        chars.append(max(len(t) for t in texts) + 2)
    if col_widths is not None:  # a minimum share of the width for each column
        total = float(sum(col_widths))
        chars = [max(c, w / total * sum(chars)) for c, w in zip(chars, col_widths,
                                                                  strict=True)]
    width_pt = box[2] * PAGE_SIZE[0] * 72
    height_pt = box[3] * PAGE_SIZE[1] * 72
    n_lines = len(cells) + 1.2 * max(h.count("\n") + 1 for h in header)
    size = min(9.0, width_pt / (sum(chars) * _TABLE_CHAR_EM), height_pt / (n_lines * _ROW_EM))
    return [c / sum(chars) for c in chars], max(5.0, size)


def _to_page_size(fig):
    """Give `fig` the report's page size, :data:`PAGE_SIZE`, laying it out again.

    A figure made at another size (a plotting module's default for notebooks) is resized
    and, unless a layout engine lays it out when drawn, tightened again.
    """
    if tuple(round(v, 2) for v in fig.get_size_inches()) == PAGE_SIZE:
        return
    fig.set_size_inches(*PAGE_SIZE)
    if fig.get_layout_engine() is None:
        with warnings.catch_warnings():  # an inset axes is left where it is: that is fine
            warnings.simplefilter("ignore", UserWarning)
            fig.tight_layout()


class Report:
    """An ordered collection of named pages, written to one PDF and to PNG files.

    A page is a matplotlib figure or a function that makes one; functions are called
    only while writing, and every figure is closed as soon as its page is written, so a
    long report never holds more than one figure. Every page is written at
    :data:`PAGE_SIZE` (A4 landscape), whatever size its figure was made at.

    Parameters
    ----------
    title : str
        Written into the PDF's metadata.

    Examples
    --------
    >>> report = Report("example")
    >>> report.add("notes", lambda: text_figure("Notes", ["one line"]), png=False)
    >>> report.n_pages, report.names
    (1, ['notes'])
    """

    def __init__(self, title):
        self.title = str(title)
        self._pages = []  # (name, figure or factory, png)

    @property
    def n_pages(self):
        """Number of pages added so far (one per figure)."""
        return len(self._pages)

    @property
    def names(self):
        """Names of the pages, in order."""
        return [name for name, _, _ in self._pages]

    def add(self, name, page, *, png=True):
        """Append a page: a figure, or a function of no arguments returning one.

        Parameters
        ----------
        name : str
            Unique name of the page (and of its PNG file).
        page : matplotlib.figure.Figure or callable
            The figure, or a function making it when the report is written.
        png : bool, default=True
            Also save the page as ``name.png``.

        Raises
        ------
        ValueError
            If a page of that name exists already.
        """
        name = str(name)
        if name in self.names:
            raise ValueError(f"a page named {name!r} exists already.")
        self._pages.append((name, page, bool(png)))

    def write(self, folder, *, pdf_name="report.pdf", metadata=None, dpi=100, n_workers=1):
        """Write ``pdf_name`` and the PNG files into `folder`.

        With more than one process the pages are dealt to parts of about equal cost, each
        drawn on a process (this one when pyplot's backend is Agg, and loky workers) into
        a PDF of its own, and the pages are
        merged in the report's order into one PDF with the same pages and metadata
        (:func:`~cstrctl.reports._render.render_parallel`). The PDF is written atomically.

        Parameters
        ----------
        folder : str or os.PathLike
            Existing folder (the workflow passes a temporary one and moves the files).
        pdf_name : str, default='report.pdf'
        metadata : dict, optional
            PDF metadata (``Subject``, ``Keywords``, ...).
        dpi : float, default=100
            Resolution of the PNG files.
        n_workers : int, default=1
            Processes drawing the pages, this one included when pyplot's backend is
            already Agg (else all are workers); 1: this process, in order.

        Returns
        -------
        dict
            ``{"pdf": path, "pngs": [paths], "n_pages": int}``.
        """
        from matplotlib.backends.backend_pdf import PdfPages  # matplotlib only when drawing

        n_workers = check_int("n_workers", n_workers, minimum=1, maximum=64)
        folder = os.fspath(folder)
        pdf_path = os.path.join(folder, pdf_name)
        info = {"Title": self.title, "Creator": "cstrctl", **(metadata or {})}
        parts = split_pages(self._pages, n_workers)
        if len(parts) > 1:
            pngs, n_pages = render_parallel(self._pages, parts, pdf_path, folder, dpi=dpi,
                                            metadata=info, to_page_size=_to_page_size)
        else:
            with atomic_write(pdf_path) as fh, PdfPages(fh, metadata=info) as pdf:
                pngs = render_pages(self._pages, pdf, folder, dpi=dpi,
                                    to_page_size=_to_page_size)
                n_pages = pdf.get_pagecount()
        return {"pdf": pdf_path, "pngs": pngs, "n_pages": n_pages}
