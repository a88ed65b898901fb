"""Check that every number a notebook's prose states is supported by the executed notebook.

A number in a markdown cell is supported when one of these holds:

- it is a numeric literal of the notebook's code (an input: ``n_samples=4000``, ``N2 = 7``);
- it equals, to the precision it is written with (half a unit of its last digit), a
  number printed by a code cell beside the markdown cell (the code cells between the
  previous and the next markdown cell), on an output line that shares a word with the
  prose around the number (the line itself or the first line of its output, a table's
  header): "the level falls to 10.2" is supported by a printed "level ... h = 10.2", not
  by an unrelated "overshoot 10.2 %". After "about", "~" or "≈" an integer may differ by
  up to 10 % and a decimal by one unit of its last digit;
- written as a percentage ("25 %"), it matches the fraction (0.25) as well;
- it is listed, with the reason, in the notebook's metadata
  ``{"cstrctl": {"given_numbers": {"1986": "year of Billings and Voon"}}}`` (years, figure
  numbers: numbers no code computes).

Anything else is a stale or unsupported number: :func:`unsupported_numbers` lists them.
Numbers inside words or symbols (``C_{b1}``, ``k_2``, ``n_h``) are not numbers of the prose,
nor are integers up to 10 inside formulas (indices and powers: ``u(k+i-1)^2``). Words are
compared with symbols reduced to one spelling (``C_{b1}`` and ``Cb1`` are ``cb1``).
"""

from __future__ import annotations

import io
import re
import tokenize
from typing import NamedTuple

__all__ = ["NUMBER", "PrintedNumber", "ProseNumber", "code_literals", "output_numbers",
           "prose_numbers", "unsupported_numbers"]

#: A decimal number not glued to a word, a symbol's subscript or another number.
NUMBER = re.compile(r"(?<![\w.^])(\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)(?![\w.]*\w)(?!\.\d)")
#: Words that make the number after them an approximate claim.
_APPROXIMATE = re.compile(r"(about|around|roughly|nearly|approximately|~|≈|\\approx|"
                          r"\\sim)\s*\$?\s*$", re.IGNORECASE)
_PERCENT = re.compile(r"\s*\\?%")
_CODE_SPAN = re.compile(r"`([^`]*)`")
_LINK_TARGET = re.compile(r"\]\([^)]*\)")
_LIST_MARKER = re.compile(r"^\s*\d+\.(?=\s)", re.MULTILINE)
_PRINTED = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_WORD = re.compile(r"[a-z][a-z0-9]+")
#: LaTeX and code spellings of a symbol reduced to one word: C_{b1}, Cb1 -> cb1; w_1 -> w1.
_SYMBOL_NOISE = re.compile(r"[_{}\\$]|\\(?:mathrm|text|operatorname)")
_MATH = re.compile(r"\$\$.*?\$\$|\$[^$]*\$", re.DOTALL)
#: Integers up to this inside formulas are notation (indices, powers), not claims.
_NOTATION_MAX = 10
#: Words too common to tie a number to a printed line.
_STOPWORDS = frozenset("""
of to in at is on by as an or be it if so we no up do the and for with from that this are
its per but not all has was one two three than then
into onto over under each every both also only more most less much many very can may
which while where when what who how there their them they these those here been being
below above after before between within without about around nearly roughly same such
printed print code cell cells shows show see gives give given other another
""".split())
_APPROX_TOLERANCE = 0.10
#: Words either side of a prose number that form its context.
_CONTEXT_WORDS = 12


class ProseNumber(NamedTuple):
    """One number of the prose: as written, its value and how close a match must be."""

    text: str
    value: float
    #: Half a unit of the last written digit, widened after "about" (see the module).
    tolerance: float
    approximate: bool
    #: Written as a percentage ("25 %"): a printed 0.25 matches too.
    percent: bool
    #: Lower-case words of the prose around the number.
    context: frozenset
    #: The prose around the number, for messages.
    excerpt: str


class PrintedNumber(NamedTuple):
    """One number printed by a code cell, with the words of its line and its heading."""

    value: float
    words: frozenset


def _words(text):
    return frozenset(_WORD.findall(_SYMBOL_NOISE.sub("", text.lower()))) - _STOPWORDS


def _decimals(text):
    mantissa = re.split("[eE]", text)[0]
    return len(mantissa.split(".")[1]) if "." in mantissa else 0


def _clean(markdown):
    """The markdown without link targets and list numbers, code spans without numbers."""
    text = _LIST_MARKER.sub(" ", _LINK_TARGET.sub("]", markdown))
    return _CODE_SPAN.sub(lambda m: " " + re.sub(r"\d", " ", m.group(1)) + " ", text)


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
    text = _clean(markdown)
    math = [m.span() for m in _MATH.finditer(text)]
    found = []
    for match in NUMBER.finditer(text):
        written = match.group(1)
        value = float(written)
        in_math = any(a <= match.start() < b for a, b in math)
        if in_math and "." not in written and value <= _NOTATION_MAX:
            continue
        exponent = int(re.split("[eE]", written)[1]) if re.search("[eE]", written) else 0
        tolerance = 0.5 * 10.0 ** (exponent - _decimals(written))
        approximate = bool(_APPROXIMATE.search(text[max(0, match.start() - 20):match.start()]))
        if approximate and _decimals(written) == 0:
            tolerance = max(tolerance, _APPROX_TOLERANCE * abs(value))
        elif approximate:
            tolerance *= 2.0
        before = text[:match.start()].split()[-_CONTEXT_WORDS:]
        after = text[match.end():].split()[:_CONTEXT_WORDS]
        context = _words(" ".join(before + after))
        percent = bool(_PERCENT.match(text, match.end()))
        excerpt = " ".join(text[max(0, match.start() - 40):match.end() + 20].split())
        found.append(ProseNumber(written, value, tolerance, approximate, percent, context,
                                 excerpt))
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


def _output_texts(cell):
    texts = []
    for output in cell.get("outputs", []):
        if output.get("output_type") == "stream":
            texts.append(output.get("text", ""))
        for mime in ("text/plain", "text/markdown", "text/latex"):
            if mime in output.get("data", {}):
                texts.append(output["data"][mime])
    return texts


def output_numbers(cells):
    """The numbers printed by some code cells (stdout, plain-text and markdown results).

    Parameters
    ----------
    cells : iterable of nbformat.NotebookNode
        Executed code cells.

    Returns
    -------
    list of PrintedNumber
        Absolute values (a prose "falls by 0.3" matches a printed -0.3), each with the
        words of its line and of the first line of its output.
    """
    printed = []
    for cell in cells:
        for text in _output_texts(cell):
            lines = [line for line in text.splitlines() if line.strip()]
            heading = _words(lines[0]) if lines else frozenset()
            for line in lines:
                words = _words(line) | heading
                for written in _PRINTED.findall(line):
                    try:
                        printed.append(PrintedNumber(abs(float(written)), words))
                    except ValueError:
                        continue
    return printed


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


def _close(number, value):
    targets = [(number.value, number.tolerance)]
    if number.percent:
        targets.append((number.value / 100, number.tolerance / 100))
    return any(abs(value - v) <= tol + 1e-12 * max(1.0, v) for v, tol in targets)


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
            if number.text in given or any(_close(number, v) for v in literals):
                continue
            if any(_close(number, p.value) and p.words & number.context for p in printed):
                continue
            near = [p.value for p in printed if _close(number, p.value)]
            why = (f"printed beside it only on lines that share no word with the prose "
                   f"({sorted(number.context)[:8]}...)" if near
                   else "printed by no code cell beside it")
            problems.append(f"markdown cell {index}: {'about ' if number.approximate else ''}"
                            f"{number.text} is {why}, and is no literal of the code and no "
                            f"given number: ...{number.excerpt}...")
    return problems
