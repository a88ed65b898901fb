"""Check that every number a notebook's prose states is supported by the executed notebook.

A number in a markdown cell is supported when one of these holds:

- it is a numeric literal of the notebook's code (an input: ``n_samples=4000``, ``N2 = 7``);
- it equals, to the precision it is written with (half a unit of its last digit), a
  number printed by the code cells beside the markdown cell (the code cells between the
  previous and the next markdown cell), so a claim is checked against the output it
  describes; after "about", "~" or "≈" an integer may differ by up to 10 % and a decimal
  by one unit of its last digit;
- written as a percentage ("25 %"), it matches the fraction (a literal 0.25) as well;
- it is listed, with the reason, in the notebook's metadata
  ``{"cstrctl": {"given_numbers": {"1986": "year of Billings and Voon"}}}`` (problem data,
  years, figure numbers: numbers no code computes).

Anything else is a stale or unsupported number: :func:`unsupported_numbers` lists them.
Numbers inside words or symbols (``C_{b1}``, ``k_2``, ``n_h``) are not numbers of the prose.
"""

from __future__ import annotations

import io
import re
import tokenize
from typing import NamedTuple

__all__ = ["NUMBER", "ProseNumber", "code_literals", "output_numbers", "prose_numbers",
           "unsupported_numbers"]

#: A decimal number not glued to a word, a symbol's subscript or another number.
NUMBER = re.compile(r"(?<![\w.^])(\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)(?![\w.]*\w)(?!\.\d)")
#: Words that make the number after them an approximate claim (10 % tolerance).
_APPROXIMATE = re.compile(r"(about|around|roughly|nearly|approximately|~|≈|\\approx|"
                          r"\\sim)\s*\$?\s*$", re.IGNORECASE)
_PERCENT = re.compile(r"\s*\\?%")
_CODE_SPAN = re.compile(r"`[^`]*`")
_LINK_TARGET = re.compile(r"\]\([^)]*\)")
_APPROX_TOLERANCE = 0.10


class ProseNumber(NamedTuple):
    """One number of the prose: as written, its value and how close a match must be."""

    text: str
    value: float
    #: Half a unit of the last written digit, widened after "about" (see the module).
    tolerance: float
    approximate: bool
    #: Written as a percentage ("25 %"): a printed 0.25 matches too.
    percent: bool


def _decimals(text):
    mantissa = re.split("[eE]", text)[0]
    return len(mantissa.split(".")[1]) if "." in mantissa else 0


def prose_numbers(markdown):
    """The numbers a markdown text states.

    Parameters
    ----------
    markdown : str
        The source of a markdown cell.

    Returns
    -------
    list of ProseNumber
        One per number, in order.
    """
    text = _LINK_TARGET.sub("]", _CODE_SPAN.sub(" ", markdown))
    found = []
    for match in NUMBER.finditer(text):
        written = match.group(1)
        value = float(written)
        exponent = int(re.split("[eE]", written)[1]) if re.search("[eE]", written) else 0
        tolerance = 0.5 * 10.0 ** (exponent - _decimals(written))
        approximate = bool(_APPROXIMATE.search(text[max(0, match.start() - 20):match.start()]))
        if approximate and _decimals(written) == 0:
            tolerance = max(tolerance, _APPROX_TOLERANCE * abs(value))
        elif approximate:
            tolerance *= 2.0
        percent = bool(_PERCENT.match(text, match.end()))
        found.append(ProseNumber(written, value, tolerance, approximate, percent))
    return found


def code_literals(nb):
    """The numeric literals of every code cell (IPython magics skipped).

    Parameters
    ----------
    nb : nbformat.NotebookNode
        The notebook.

    Returns
    -------
    list of float
    """
    values = []
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        source = "\n".join(line for line in cell.source.splitlines()
                           if not line.lstrip().startswith(("%", "!")))
        try:
            tokens = list(tokenize.generate_tokens(io.StringIO(source + "\n").readline))
        except (tokenize.TokenError, SyntaxError):  # not Python: no literals to read
            continue
        for token in tokens:
            if token.type == tokenize.NUMBER:
                try:
                    values.append(float(token.string.replace("_", "")))
                except ValueError:  # complex literals are not prose numbers
                    continue
    return values


def _output_text(cell):
    parts = []
    for output in cell.get("outputs", []):
        if output.get("output_type") == "stream":
            parts.append(output.get("text", ""))
        for mime in ("text/plain", "text/markdown", "text/latex"):
            if mime in output.get("data", {}):
                parts.append(output["data"][mime])
        if output.get("output_type") == "error":
            parts.append(" ".join(output.get("traceback", [])))
    return "\n".join(parts)


def output_numbers(cells):
    """The numbers printed by some code cells (stdout, plain-text and markdown results).

    Parameters
    ----------
    cells : iterable of nbformat.NotebookNode
        Executed code cells.

    Returns
    -------
    list of float
        Absolute values (a prose "falls by 0.3" matches a printed -0.3).
    """
    number = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
    values = []
    for cell in cells:
        for written in number.findall(_output_text(cell)):
            try:
                values.append(abs(float(written)))
            except ValueError:
                continue
    return values


def _beside(nb, index):
    """The code cells between the markdown cells before and after cell ``index``."""
    cells = nb.cells
    before, after = [], []
    i = index - 1
    while i >= 0 and cells[i].cell_type == "code":
        before.append(cells[i])
        i -= 1
    i = index + 1
    while i < len(cells) and cells[i].cell_type == "code":
        after.append(cells[i])
        i += 1
    return before + after


def unsupported_numbers(nb):
    """The numbers of the markdown cells that nothing in the executed notebook supports.

    Parameters
    ----------
    nb : nbformat.NotebookNode
        An executed notebook (its code cells carry their outputs).

    Returns
    -------
    list of str
        One line per unsupported number: the cell, the number as written and its context.
    """
    given = {str(key) for key in nb.metadata.get("cstrctl", {}).get("given_numbers", {})}
    literals = [abs(v) for v in code_literals(nb)]
    problems = []
    for index, cell in enumerate(nb.cells):
        if cell.cell_type != "markdown":
            continue
        printed = output_numbers(_beside(nb, index))
        for number in prose_numbers(cell.source):
            written, approximate = number.text, number.approximate
            if written in given:
                continue
            targets = [(number.value, number.tolerance)]
            if number.percent:
                targets.append((number.value / 100, number.tolerance / 100))
            if any(abs(v - value) <= tol + 1e-12 * max(1.0, value)
                   for value, tol in targets for v in literals + printed):
                continue
            where = cell.source.find(written)
            context = cell.source[max(0, where - 40):where + len(written) + 20]
            context = " ".join(context.split())
            problems.append(f"markdown cell {index}: {'about ' if approximate else ''}"
                            f"{written} is printed by no code cell beside it, is no literal "
                            f"of the code and no given number (...{context}...)")
    return problems
