"""The defaults ``cstrctl --help`` quotes are the library's: the parser (light, built from
:mod:`cstrctl._constants` alone) leaves these options at None so the object's own default
applies, and its help text quotes that default, which must not drift from it."""

from __future__ import annotations

import argparse
import inspect
import re

import pytest

from cstrctl.cli._parser import build_parser
from cstrctl.data import IdentificationConfig
from cstrctl.notebook_pdfs import notebook_pdfs
from cstrctl.validation import validate_model
from cstrctl.workflow import RunConfig

#: A help text ending in a number in parentheses: the default it quotes.
QUOTE = re.compile(r"\((-?\d+(?:\.\d+)?)\)$")


def _default(function, name):
    return inspect.signature(function).parameters[name].default


#: (command, option) -> the default of the library object the option goes to.
LIBRARY_DEFAULTS = {
    ("data", "--samples"): IdentificationConfig().n_samples,
    ("data", "--seed"): IdentificationConfig().seed,
    ("data", "--noise"): IdentificationConfig().noise_std,
    ("notebooks", "--timeout"): _default(notebook_pdfs, "timeout"),
    ("validate", "--k"): _default(validate_model, "k"),
    ("validate", "--max-lag"): _default(validate_model, "max_lag"),
    ("validate", "--confidence"): _default(validate_model, "confidence"),
    ("validate", "--alpha"): _default(validate_model, "alpha"),
    ("fit", "--k"): RunConfig().validation.k,
}


def _quoted_defaults():
    """``{(command, option): number}`` of every help text that quotes a number."""
    parser = build_parser()
    (commands,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    quoted = {}
    for command, sub in commands.choices.items():
        for action in sub._actions:
            match = QUOTE.search(action.help or "")
            if match and action.option_strings:
                quoted[command, action.option_strings[0]] = float(match.group(1))
    return quoted


def test_every_quoted_default_is_known():
    assert set(_quoted_defaults()) == set(LIBRARY_DEFAULTS)


@pytest.mark.parametrize("key", sorted(LIBRARY_DEFAULTS))
def test_a_quoted_default_is_the_librarys(key):
    assert _quoted_defaults()[key] == LIBRARY_DEFAULTS[key]
    assert build_parser().parse_args([key[0], *_required(key[0])]).__dict__[
        key[1].lstrip("-").replace("-", "_")] is None  # left to the library


def _required(command):
    return {"data": ["--out", "x.npz"], "validate": ["--model", "m.npz", "--data", "d.npz"],
            "fit": ["--data", "d.npz", "--out", "m.npz"], "notebooks": []}[command]
