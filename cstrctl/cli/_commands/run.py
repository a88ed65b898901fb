"""``cstrctl run``: the whole workflow, its report and ``summary.json``."""

from __future__ import annotations

import logging
import os
import sys

from cstrctl import workflow

__all__ = ["main"]


def _stage_log():
    """A handler showing the workflow's per-stage lines on a stderr that is no terminal
    (a terminal has the progress bar instead), or None."""
    if sys.stderr.isatty():
        return None
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("cstrctl run: %(message)s"))
    logger = logging.getLogger("cstrctl.workflow")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    return handler


def main(args):
    """Check the configuration file, then run every stage and write the report.

    One line per finished stage with its elapsed time goes to stderr when stderr is not a
    terminal; the run's warnings (``summary.json``'s ``warnings``) go to stderr at the end.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``cstrctl run`` options.

    Returns
    -------
    int
        0.
    """
    import matplotlib  # the run draws only into files

    matplotlib.use("Agg")  # so this process draws a share of the report's pages too
    config = workflow.load_config(args.config)  # every key checked before any work
    out = {} if args.out is None else {"out_dir": args.out}
    handler = _stage_log()
    try:
        summary = workflow.run(config, **out, quick=args.quick)
    finally:
        if handler is not None:
            logging.getLogger("cstrctl.workflow").removeHandler(handler)
    folder = os.path.dirname(summary["files"][-1]) or "."
    n_figures = sum(path.endswith(".png") for path in summary["files"])
    models = ", ".join(summary["models"].values())
    print(f"wrote {summary['report']['n_pages']}-page report, summary.json, "
          f"{n_figures} figures" + (f" and the models ({models})" if models else "")
          + f" to {folder}")
    for warning in summary["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)
    return 0
