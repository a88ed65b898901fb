"""The notebooks: fresh-kernel runs, PDFs, summaries, exercises, and prose numbers that hold.

Running a notebook is slow (a kernel per notebook): those tests are marked ``slow`` and
still run in CI, which runs plain ``python3 -m pytest``. Each executed notebook must
show a figure, pass its exercises' checks (the solution cells assert the expected
results), state no number in its prose that its outputs do not support
(:mod:`_notebook_numbers`), catch a number planted into its prose, and convert to PDF.
The checker itself is tested here on small notebooks built in the test (fast).
"""

from __future__ import annotations

import copy
import importlib.util
import json
import pathlib
import re
import shutil

import pytest

NOTEBOOK_DIR = pathlib.Path(__file__).resolve().parent.parent / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
#: Per-cell timeout (s): the NNMPC notebook fits its control model in one cell, which takes
#: minutes on a loaded 2-core machine (7 min at load 15-23).
CELL_TIMEOUT = 900


def _load_checker():
    # tests/ is no package and pytest imports in importlib mode: load the helper by path
    path = pathlib.Path(__file__).with_name("_notebook_numbers.py")
    spec = importlib.util.spec_from_file_location("_notebook_numbers", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_checker = _load_checker()
prose_numbers, unsupported_numbers = _checker.prose_numbers, _checker.unsupported_numbers


def test_notebooks_exist_numbered_and_without_outputs():
    assert NOTEBOOKS, f"no notebooks in {NOTEBOOK_DIR}"
    for path in NOTEBOOKS:
        assert path.name[:2].isdigit() and path.name[2] == "_", path.name
        nb = json.loads(path.read_text())
        for cell in nb["cells"]:
            if cell["cell_type"] == "code":
                assert cell["outputs"] == [] and cell["execution_count"] is None, \
                    f"{path.name}: outputs are stored; clear them before committing"
        assert any(c["cell_type"] == "markdown" for c in nb["cells"])


def _sections(nb):
    """Index of the markdown cell opening each ``## `` section, by title."""
    return {cell.source.splitlines()[0][3:].strip(): i for i, cell in enumerate(nb.cells)
            if cell.cell_type == "markdown" and cell.source.startswith("## ")}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_ends_with_summary_and_checked_exercises(path):
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.read(path, as_version=4)
    sections = _sections(nb)
    assert "Summary" in sections and "Exercises" in sections, sorted(sections)
    summary, exercises = sections["Summary"], sections["Exercises"]
    assert summary < exercises and max(sections.values()) == exercises, \
        "the summary and then the exercises end the notebook"
    # the summary's numbers are printed by a code cell computed from the results
    assert any(c.cell_type == "code" and "print(" in c.source
               for c in nb.cells[summary:exercises])
    tasks = re.findall(r"^\d+\. \*\*", nb.cells[exercises].source, flags=re.MULTILINE)
    assert 2 <= len(tasks) <= 3, f"{len(tasks)} exercises"
    solutions = [c for c in nb.cells[exercises + 1:] if c.cell_type == "code"]
    assert len(solutions) == len(tasks)
    for number, cell in enumerate(solutions, start=1):
        assert cell.source.startswith(f"# Solution {number}"), cell.source[:40]
        assert "assert " in cell.source, f"solution {number} checks no expected result"
        assert "hide-input" in cell.metadata.get("tags", [])
    for number, reason in nb.metadata.get("cstrctl", {}).get("given_numbers", {}).items():
        assert reason.strip(), f"given number {number} has no reason"


def _plant_stale_number(nb):
    """Change the first computed decimal number of the prose (one no literal of the code
    gives) by 37 % in place; return it as now written, or None if the prose quotes none."""
    literals = [abs(v) for v in _checker.code_literals(nb)]
    for cell in nb.cells:
        if cell.cell_type != "markdown":
            continue
        for number in prose_numbers(cell.source):
            if ("." in number.text and number.text in cell.source
                    and not any(abs(v - number.value) <= number.tolerance for v in literals)):
                decimals = len(number.text.split(".")[1])
                stale = f"{number.value * 1.37 + 0.5:.{decimals}f}"
                cell.source = cell.source.replace(number.text, stale, 1)
                return stale
    return None


def _plant_near_miss(nb):
    """Add to the summary a sentence with the words of a line its code cell printed and
    that line's first decimal number off by 37 %; return the number as written."""
    summary = _sections(nb)["Summary"]
    cell = next(c for c in nb.cells[summary:] if c.cell_type == "code")
    text = "".join(o.get("text", "") for o in cell.outputs)
    line = next(line for line in text.splitlines() if re.search(r"\d\.\d", line))
    written = re.search(r"\d+\.\d+", line).group()
    stale = f"{float(written) * 1.37 + 0.5:.{len(written.split('.')[1])}f}"
    words = " ".join(re.findall(r"[A-Za-z]{3,}", line)[:6])
    nb.cells[summary].source += f"\n\nIn short, {words}: {stale}."
    return stale


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path):
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")

    nb = nbformat.read(path, as_version=4)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(path.parent)}})
    client.execute()  # raises on the first failing cell: a solution's check included
    images = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if "data" in o and "image/png" in o["data"]]
    assert images, f"{path.name} shows no figure"
    html_only = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
                 if "data" in o and "text/html" in o["data"] and "text/plain" not in o["data"]]
    assert not html_only, f"{path.name} has HTML-only outputs (not nbconvert-friendly)"
    assert unsupported_numbers(nb) == [], "the prose states numbers the outputs do not"

    # the check can fail: a number changed in the prose, and notebook 06's old claim
    for plant in (_plant_stale_number, _plant_near_miss):
        planted = copy.deepcopy(nb)
        stale = plant(planted)
        if stale is not None:  # a notebook may quote no computed decimal in its prose
            assert any(f" {stale} is" in line for line in unsupported_numbers(planted)), \
                f"{plant.__name__}: {stale} not caught"
    if path.stem == "06_nnmpc":
        planted = copy.deepcopy(nb)
        cell = next(c for c in planted.cells if c.cell_type == "markdown"
                    and "lowest setpoint" in c.source)
        cell.source = cell.source.replace("falls below anything in its training data",
                                          "falls to about 4")
        assert any("about 4 is" in line for line in unsupported_numbers(planted))

    if shutil.which("xelatex") and shutil.which("pandoc"):
        nbconvert = pytest.importorskip("nbconvert")
        pdf, _ = nbconvert.PDFExporter().from_notebook_node(nb)
        assert pdf[:5] == b"%PDF-" and len(pdf) > 20_000


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("xelatex") is None or shutil.which("pandoc") is None,
                    reason="TeX (xelatex, pandoc) is not installed")
def test_notebook_converts_to_pdf(tmp_path):
    from cstrctl.notebook_pdfs import notebook_pdfs

    (pdf,) = notebook_pdfs(NOTEBOOK_DIR, tmp_path, timeout=CELL_TIMEOUT,
                           names=["01_plant"])
    pdf = pathlib.Path(pdf)
    assert pdf.name == "01_plant.pdf"
    assert pdf.stat().st_size > 20_000
    assert pdf.read_bytes()[:5] == b"%PDF-"


# ------------------------------------------------------------ the prose-number checker
def _notebook(*cells, given=None):
    """A small executed notebook: ``("md", text)``, ``("code", source, printed)``."""
    nbformat = pytest.importorskip("nbformat")
    nb = nbformat.v4.new_notebook()
    for kind, source, *printed in cells:
        if kind == "md":
            nb.cells.append(nbformat.v4.new_markdown_cell(source))
        else:
            cell = nbformat.v4.new_code_cell(source)
            cell.outputs = [nbformat.v4.new_output("stream", name="stdout", text=text)
                            for text in printed]
            nb.cells.append(cell)
    if given:
        nb.metadata["cstrctl"] = {"given_numbers": given}
    return nb


LEVEL = ("code", "h = run()", "the level falls to h = 10.2 l at t = 75.4 s")
METRICS = ("code", "m = metrics()", "max overshoot 4.11 %  IAE 47.29")


@pytest.mark.parametrize("cells, given, stale", [
    # supported: printed beside, same precision, a shared word
    ([("md", "The level falls to 10.2 l."), LEVEL], None, []),
    ([("md", "The level falls to about 10."), LEVEL], None, []),
    ([LEVEL, ("md", "The level fell to 10 at most.")], None, []),
    # stale: notebook 06's old claim, against a figure showing 10.2
    ([("md", "The level falls to about 4."), LEVEL], None, ["about 4"]),
    # a close number on an unrelated line does not support it
    ([("md", "The level falls to about 4."), LEVEL, METRICS], None, ["about 4"]),
    ([("md", "The level falls to 4.11."), LEVEL, METRICS], None, ["4.11"]),
    # precision: half a unit of the last written digit
    ([("md", "The level falls to 10.21."), LEVEL], None, ["10.21"]),
    ([("md", "The level falls to 10.25 l."), LEVEL], None, ["10.25"]),
    ([("md", "After about 80 s the level is low."), LEVEL], None, []),
    ([("md", "After about 90 s the level is low."), LEVEL], None, ["about 90"]),
    # only the code cells beside the markdown cell count
    ([LEVEL, ("md", "## Next"), ("md", "The level falls to 10.2 l.")], None, ["10.2"]),
    # literals of the code are inputs; percentages match fractions
    ([("code", "split(0.25)"), ("md", "the last 25 % and 8000 samples")], None, ["8000"]),
    ([("code", "split(0.25); n_samples = 8000"), ("md", "the last 25 % and 8000 samples")],
     None, []),
    # given numbers, symbols and notation
    ([("md", "Billings and Voon (1986)")], {"1986": "year of the paper"}, []),
    ([("md", "Billings and Voon (1986)")], None, ["1986"]),
    ([("md", "$C_{b1} = 24.9$ and $k_1 = k_2$, $u(k+i-1)^2$"),
      ("code", "plant.params", "CSTRParams(Cb1=24.9, Cb2=0.1)")], None, []),
    ([("md", "$C_{b1} = 24.8$"), ("code", "plant.params", "CSTRParams(Cb1=24.9)")],
     None, ["24.8"]),
    ([("md", "1. **First.**\n2. **Second.**\n3. **Third.**")], None, []),
])
def test_unsupported_numbers_finds_exactly_the_stale_ones(cells, given, stale):
    found = unsupported_numbers(_notebook(*cells, given=given))
    assert len(found) == len(stale), found
    for line, text in zip(found, stale, strict=True):
        assert f" {text} is" in line, line


def test_prose_numbers_reads_precision_percent_and_approximation():
    numbers = prose_numbers("about 55 s, 21.4764 mol/l, 25 %, ~0.52, `n_samples=300`, "
                            "$C_{b1}$ and [a link](http://x/3.5)")
    assert [n.text for n in numbers] == ["55", "21.4764", "25", "0.52"]
    about, exact, percent, approx = numbers
    assert about.approximate and about.tolerance == pytest.approx(5.5)
    assert exact.tolerance == pytest.approx(0.5e-4) and not exact.approximate
    assert percent.percent and approx.approximate and approx.tolerance == pytest.approx(0.01)
