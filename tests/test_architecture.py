"""The import graph is the architecture: imports go one way (docs/design.md, section 4).

Each module's imports of the package are read from its source (top-level and
function-local alike), grouped by layer, and checked against the allowed direction.
"""

import ast
import pathlib

import pytest

PACKAGE = pathlib.Path(__file__).resolve().parents[1] / "cstrctl"

#: Layers from the bottom up; a module may import its own layer and those below it.
LAYERS = (
    ("_constants", "_validate", "_version", "_compiled", "_threads", "_parallel"),
    ("plotting",),
    ("plant", "excitation"),
    ("data",),
    ("narx",),
    ("validation",),
    ("controllers", "metrics", "scenarios"),
    ("simulation",),
    ("testing", "reports", "notebook_pdfs"),
    ("workflow",),
    ("sweep",),
    ("cli",),
)
_RANK = {name: rank for rank, names in enumerate(LAYERS) for name in names}


def _layer(module):
    """``cstrctl.narx._model`` -> ``narx``; ``cstrctl`` itself -> None."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def _module_name(path):
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path):
    """The cstrctl modules a file imports (absolute names), with line numbers."""
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module.startswith("cstrctl"):
                yield node.module, node.lineno
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("cstrctl"):
                    yield alias.name, node.lineno


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if _module_name(p) != "cstrctl")


def test_every_layer_is_known():
    unknown = {_layer(_module_name(p)) for p in MODULES} - set(_RANK)
    assert not unknown, f"add these modules to LAYERS: {sorted(unknown)}"


def _upward(module, path):
    """The imports of `path` (the module `module`) that reach a higher layer."""
    here = _layer(module)
    return [f"line {line}: {target}" for target, line in _imports(path)
            if _layer(target) is not None and _RANK[_layer(target)] > _RANK[here]]


@pytest.mark.parametrize("path", MODULES, ids=lambda p: _module_name(p))
def test_imports_go_one_way(path):
    upward = _upward(_module_name(path), path)
    assert not upward, f"{_module_name(path)} imports a higher layer: {upward}"


def test_an_upward_import_is_caught(tmp_path):
    path = tmp_path / "plant.py"
    path.write_text("import numpy\n\ndef f():\n    from cstrctl.workflow import run\n")
    assert _upward("cstrctl.plant", path) == ["line 4: cstrctl.workflow"]
    assert _upward("cstrctl.cli", path) == []


@pytest.mark.parametrize("path", sorted((PACKAGE / "plotting").glob("*.py")),
                         ids=lambda p: p.stem)
def test_plotting_imports_no_computing_module(path):
    targets = [t for t, _ in _imports(path) if _layer(t) not in ("_constants", "plotting")]
    assert not targets, f"{path.name} imports {targets}"
