"""The ``cstrctl`` command: one subcommand per stage of the workflow."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


def _cmd_data(args):
    from cstrctl.data import IdentificationConfig, generate_identification_data

    config = IdentificationConfig(n_samples=args.samples, seed=args.seed,
                                  excitation=args.excitation, noise_std=args.noise,
                                  output_limits=tuple(args.limit_output)
                                  if args.limit_output else None)
    dataset = generate_identification_data(config, progress=sys.stderr.isatty())
    dataset.save(args.out)
    print(f"wrote {dataset.n_samples} samples (dt = {dataset.dt} s, "
          f"{len(dataset.segment_starts)} segment(s)) to {args.out}")
    return 0


def _add_data_parser(subparsers):
    p = subparsers.add_parser("data", help="generate identification data (npz)")
    p.add_argument("--samples", type=int, default=8000, help="number of samples (8000)")
    p.add_argument("--seed", type=int, default=0, help="random seed (0)")
    p.add_argument("--excitation", default="random_steps",
                   choices=["random_steps", "aprbs", "prbs"], help="input signal")
    p.add_argument("--noise", type=float, default=0.0,
                   help="measurement noise standard deviation on Cb (0)")
    p.add_argument("--limit-output", type=float, nargs=2, metavar=("LOW", "HIGH"),
                   help="MATLAB's output limiting: restart when Cb leaves [LOW, HIGH]")
    p.add_argument("--out", required=True, help="output file (.npz)")
    p.set_defaults(func=_cmd_data)


def _cmd_run(args):
    from cstrctl.workflow import load_config, run

    config = load_config(args.config)  # every key checked before any work
    summary = run(config, args.out, quick=args.quick)
    print(f"wrote {summary['report']['n_pages']}-page report, summary.json and "
          f"{len(summary['files']) - 2} figures to {args.out}")
    return 0


def _add_run_parser(subparsers):
    p = subparsers.add_parser(
        "run", help="the whole workflow: data, NARX fit, validation, every controller, "
                    "report.pdf + summary.json")
    p.add_argument("--config", metavar="FILE.toml",
                   help="TOML file changing any parameter (sections [plant], [data], "
                        "[network], [training], [validation], [controller], [scenarios], "
                        "[seeds])")
    p.add_argument("--out", default="reports", help="output folder (reports/)")
    p.add_argument("--quick", action="store_true",
                   help="smaller data and shorter scenarios (under a minute)")
    p.set_defaults(func=_cmd_run)


def _cmd_notebooks(args):
    from cstrctl.reports import notebook_pdfs

    try:
        written = notebook_pdfs(args.notebooks, args.out, timeout=args.timeout,
                                names=args.only or None, progress=sys.stderr.isatty())
    except RuntimeError as exc:  # a notebook failed to execute or convert
        print(f"cstrctl notebooks: error: {exc}", file=sys.stderr)
        return 1
    for path in written:
        print(f"wrote {path}")
    return 0


def _add_notebooks_parser(subparsers):
    p = subparsers.add_parser(
        "notebooks", help="execute the notebooks and convert each to PDF (nbconvert, TeX)")
    p.add_argument("--notebooks", default="notebooks", help="notebook folder (notebooks/)")
    p.add_argument("--out", default="reports", help="output folder for the PDFs (reports/)")
    p.add_argument("--timeout", type=int, default=600, help="per-cell timeout in s (600)")
    p.add_argument("--only", nargs="+", metavar="NAME",
                   help="only these notebooks (file names or stems, e.g. 01_plant)")
    p.set_defaults(func=_cmd_notebooks)


def build_parser():
    """The argument parser with every subcommand."""
    from cstrctl import __version__

    parser = argparse.ArgumentParser(
        prog="cstrctl",
        description="Neural NARX identification and model predictive control of a CSTR.")
    parser.add_argument("--version", action="version", version=f"cstrctl {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    _add_data_parser(subparsers)
    _add_run_parser(subparsers)
    _add_notebooks_parser(subparsers)
    return parser


def main(argv=None):
    """Entry point of the ``cstrctl`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return args.func(args)
    except (ValueError, TypeError, OSError) as exc:
        print(f"cstrctl {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
