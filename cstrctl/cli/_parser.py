"""The argument parser of ``cstrctl``, built from :mod:`cstrctl._constants` alone.

Building it imports nothing heavy (no scikit-learn, python-control, cvxpy or
matplotlib), so ``cstrctl --help`` is quick. Options whose default belongs to a library
object default to None here and are left out of the call, so the object's own default
applies (the help text quotes it).
"""

from __future__ import annotations

import argparse
import keyword

from cstrctl import __version__
from cstrctl._constants import (
    ACTIVATIONS,
    CONTROLLERS,
    CSV_DELIMITERS,
    DATA_FORMATS,
    DECIMAL_MARKS,
    DEFAULT_METHOD,
    EXCITATIONS,
    LOSSES,
    METHODS,
    MODEL_PRESETS,
    SCENARIOS,
    SWEEP_ENGINES,
)

__all__ = ["COMMANDS", "build_parser", "command_module"]

#: Subcommands, each run by the module :func:`command_module` names.
COMMANDS = ("data", "import", "run", "notebooks", "control", "bench", "validate", "fit", "sweep")


def command_module(command):
    """The module that runs a subcommand: ``cstrctl.cli._commands.<command>``.

    A subcommand that is a Python keyword gets a trailing underscore (``import`` runs in
    ``import_``), as PEP 8 names such identifiers.

    Parameters
    ----------
    command : str
        One of :data:`COMMANDS`.

    Returns
    -------
    str
        The module's absolute name.
    """
    name = f"{command}_" if keyword.iskeyword(command) else command
    return f"cstrctl.cli._commands.{name}"


def _add_data(subparsers):
    p = subparsers.add_parser("data", help="generate identification data (npz)")
    p.add_argument("--samples", type=int, help="number of samples (8000)")
    p.add_argument("--seed", type=int, help="random seed (0)")
    p.add_argument("--excitation", choices=EXCITATIONS,
                   help=f"input signal ({EXCITATIONS[0]})")
    p.add_argument("--noise", type=float,
                   help="measurement noise standard deviation on Cb (0)")
    p.add_argument("--limit-output", type=float, nargs=2, metavar=("LOW", "HIGH"),
                   help="MATLAB's output limiting: restart when Cb leaves [LOW, HIGH]")
    p.add_argument("--out", required=True, help="output file (.npz)")


def _add_import(subparsers):
    p = subparsers.add_parser(
        "import", help="read a record from CSV, MATLAB .mat or plain npz arrays into a "
                       "cstrctl dataset (npz) for fit and validate")
    p.add_argument("file", metavar="FILE",
                   help="the record: .csv/.tsv/.txt (header row), .mat (v4-v7; vectors or "
                        "con2seq cell arrays) or .npz of arrays")
    p.add_argument("--out", required=True, metavar="DATA.npz", help="dataset file to write")
    p.add_argument("--dt", type=float,
                   help="sample time in s (else from --time, or a Ts/dt variable of a .mat "
                        "or .npz file)")
    p.add_argument("--format", choices=DATA_FORMATS, help="format (from the extension)")
    p.add_argument("--u", metavar="NAME", help="column or variable of the input (u)")
    p.add_argument("--y", metavar="NAME", help="column or variable of the output (y)")
    p.add_argument("--time", metavar="NAME",
                   help="column or variable of uniformly spaced sample times in s")
    p.add_argument("--segment", metavar="NAME",
                   help="column or variable of segment labels (a new segment where the "
                        "label changes)")
    p.add_argument("--delimiter", choices=tuple(CSV_DELIMITERS),
                   help="CSV delimiter (sniffed among comma, semicolon and tab)")
    p.add_argument("--decimal", choices=DECIMAL_MARKS,
                   help=f"CSV decimal mark ({DECIMAL_MARKS[0]})")


def _add_run(subparsers):
    p = subparsers.add_parser(
        "run", help="the whole workflow: data, NARX fit, validation, every controller, "
                    "report.pdf + summary.json")
    p.add_argument("--config", metavar="FILE.toml",
                   help="TOML file changing any parameter (sections [plant], [data], "
                        "[test_data], [best_data], [control_data], [validation], [models], "
                        "[sweep], [mpc], [nnmpc], [nmpc], [lmpc], [pi], [scenarios])")
    p.add_argument("--out", help="output folder (reports/)")
    p.add_argument("--quick", action="store_true",
                   help="smaller data and shorter scenarios (under a minute on two cores)")


def _add_notebooks(subparsers):
    p = subparsers.add_parser(
        "notebooks", help="execute the notebooks and convert each to PDF (nbconvert, TeX)")
    p.add_argument("--notebooks", help="notebook folder (notebooks/)")
    p.add_argument("--out", help="output folder for the PDFs (reports/)")
    p.add_argument("--timeout", type=int, help="per-cell timeout in s (600)")
    p.add_argument("--only", nargs="+", metavar="NAME",
                   help="only these notebooks (file names or stems, e.g. 01_plant)")


def _add_model_option(p):
    p.add_argument("--model", metavar="MODEL.npz",
                   help="NARX model of the NNMPC (NARXModel.save, e.g. DIR/models/"
                        "control.npz of a run); without it the run's control model is "
                        "fitted as `cstrctl run` does (up to [models] control_fits fits "
                        "of about 10 CPU s each; the default run's first fit is kept)")
    _add_config_options(p)


def _add_config_options(p):
    p.add_argument("--config", metavar="FILE.toml",
                   help="the run's configuration file (as `cstrctl run --config`): plant, "
                        "records, models, controllers and scenario settings")
    p.add_argument("--quick", action="store_true",
                   help="the settings of `cstrctl run --quick` (smaller data, 40-s "
                        "scenarios)")


def _add_control(subparsers):
    p = subparsers.add_parser("control", help="one controller on one closed-loop scenario, "
                                              "set up as `cstrctl run` does; prints the "
                                              "metrics")
    p.add_argument("--scenario", default="steps",
                   help=f"scenario: {', '.join(SCENARIOS)}, or a [[scenarios.custom]] or "
                        f"mismatch scenario of --config (steps)")
    p.add_argument("--controller", default=CONTROLLERS[0], choices=CONTROLLERS,
                   help=f"controller ({CONTROLLERS[0]})")
    _add_model_option(p)
    p.add_argument("--method", choices=METHODS,
                   help=f"optimiser of nnmpc and nmpc (the run's: {DEFAULT_METHOD})")
    p.add_argument("--seed", type=int, help="scenario seed (the run's: 0)")
    p.add_argument("--save", metavar="FILE.npz", help="save the closed-loop record")
    p.add_argument("--plot", metavar="FILE.png", help="save the figure (png, pdf, svg)")


def _add_bench(subparsers):
    p = subparsers.add_parser(
        "bench", help="every controller (and every MPC method): per-step solve time and "
                      "closed-loop metrics")
    p.add_argument("--scenarios", nargs="+", default=["steps"],
                   help=f"scenarios: {', '.join(SCENARIOS)}, or [[scenarios.custom]] or "
                        f"mismatch scenarios of --config (steps)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLERS),
                   choices=CONTROLLERS, help="controllers (all)")
    _add_model_option(p)
    p.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")


def _add_validate(subparsers):
    p = subparsers.add_parser(
        "validate", help="fit statistics and Billings-Voon correlation tests of a NARX model")
    p.add_argument("--model", required=True, metavar="MODEL.npz",
                   help="NARX model written by NARXModel.save")
    p.add_argument("--data", required=True, nargs="+", metavar="FILE.npz",
                   help="one or more records written by `cstrctl data` or `cstrctl import` "
                        "(named by file)")
    p.add_argument("--k", type=int, help="k-step-ahead horizon, samples (7)")
    p.add_argument("--max-lag", type=int, help="largest correlation lag (25)")
    p.add_argument("--confidence", type=float,
                   help="confidence level of the band z/sqrt(N) (0.95)")
    p.add_argument("--alpha", type=float, help="level of each test's verdict (0.05)")
    p.add_argument("--json", metavar="FILE", help="also write statistics and tests as JSON")


def _add_fit(subparsers):
    p = subparsers.add_parser(
        "fit", help="fit a NARX model (MLPRegressor + Levenberg-Marquardt) to a record")
    p.add_argument("--data", required=True, metavar="FILE.npz",
                   help="training record written by `cstrctl data` or `cstrctl import`")
    p.add_argument("--out", required=True, metavar="MODEL.npz", help="model file to write")
    p.add_argument("--preset", choices=MODEL_PRESETS, default=MODEL_PRESETS[0],
                   help="the run's models: paper: 4-7-1 one-step LM at the data's dt; best: "
                        "the best recipe (40 input lags at 5 s); control: the NNMPC's model "
                        f"(a tank filter of the input, one-step LM) ({MODEL_PRESETS[0]})")
    p.add_argument("--hidden", type=int, help="hidden units")
    p.add_argument("--na", type=int, help="output lags")
    p.add_argument("--nb", type=int, help="input lags")
    p.add_argument("--nk", type=int, help="input delay")
    p.add_argument("--activation", choices=ACTIVATIONS, help="hidden activation")
    p.add_argument("--loss", choices=LOSSES, help="training loss")
    p.add_argument("--horizon", type=int, help="window length of the multi-step losses")
    p.add_argument("--multiple", type=int,
                   help="model sample time as a multiple of the data's")
    p.add_argument("--alpha", type=float, help="weight decay")
    p.add_argument("--early-stopping", action="store_true",
                   help="stop on the last 25%% of the record as a validation block")
    p.add_argument("--seed", type=int, help="random_state of the network (the preset's: 0)")
    p.add_argument("--fits", type=int, metavar="N",
                   help="fits at most, from --seed on, until the model's steady states agree "
                        "with the run's plant's on its control region (the run's [models] "
                        "control_fits with --preset control, else one fit; 1 for a record "
                        "of another plant than the configuration's)")
    _add_config_options(p)
    p.add_argument("--k", type=int, help="k of the k-step error in the summary (7)")
    p.add_argument("--test", nargs="*", default=[], metavar="FILE.npz",
                   help="records to score the model on, besides the training record")


def _add_sweep(subparsers):
    p = subparsers.add_parser(
        "sweep", help="robustness study: every case of a spec (plants, noise, seeds, "
                      "scenarios, controllers, settings) as one closed loop, on joblib or "
                      "Dask; results.parquet + sweep.pdf")
    p.add_argument("spec", metavar="SPEC.toml",
                   help="the sweep: [sweep] name, base; [base.SECTION] run configuration; "
                        "[grid] axes; [lhs] n, seed, ranges (docs/sweeps.md)")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="folder of results.parquet, sweep.json, models/, sweep.pdf")
    engine = p.add_mutually_exclusive_group()
    engine.add_argument("--workers", type=int, metavar="N",
                        help=f"engine {SWEEP_ENGINES[0]}: N joblib processes (every core)")
    engine.add_argument("--dask-local", type=int, metavar="N",
                        help=f"engine {SWEEP_ENGINES[1]}: a Dask LocalCluster of N "
                             f"worker processes")
    engine.add_argument("--scheduler", metavar="ADDRESS",
                        help=f"engine {SWEEP_ENGINES[2]}: an existing Dask cluster, by its "
                             f"scheduler's address (tcp://HOST:8786)")
    p.add_argument("--resume", action="store_true",
                   help="run only the cases missing from DIR (an interrupted sweep)")
    p.add_argument("--limit", type=int, metavar="N",
                   help="only the first N cases of the design (--resume completes it)")
    p.add_argument("--no-report", action="store_true", help="skip sweep.pdf and the PNGs")


def build_parser():
    """The argument parser with every subcommand.

    Returns
    -------
    argparse.ArgumentParser
        ``parse_args`` gives the subcommand's name in ``command`` (one of
        :data:`COMMANDS`, None without one).
    """
    parser = argparse.ArgumentParser(
        prog="cstrctl",
        description="Neural NARX identification and model predictive control of a CSTR.")
    parser.add_argument("--version", action="version", version=f"cstrctl {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for add in (_add_data, _add_import, _add_run, _add_notebooks, _add_control, _add_bench,
                _add_validate, _add_fit, _add_sweep):
        add(subparsers)
    return parser
