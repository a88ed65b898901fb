"""``cstrctl bench``: every controller (every MPC method) on the scenarios, with timings."""

from __future__ import annotations

import json
import sys

from cstrctl._constants import METHODS
from cstrctl.cli._commands._setup import (
    controllers,
    nnmpc_models,
    run_setup,
    select_scenarios,
)
from cstrctl.simulation import run_closed_loop
from cstrctl.workflow import make_scenarios, run_metadata

__all__ = ["main"]

_COLUMNS = ("iae", "ise", "tv_u", "max_overshoot", "max_settling_time", "n_unsettled",
            "max_abs_offset", "time_on_bound", "n_failed", "solve_ms_median", "solve_ms_p95")
_HEADER = ("scenario", "controller", "IAE", "ISE", "TV(u)", "overshoot %", "settling s",
           "unsettled", "max|offset|", "on bound s", "failed", "ms median", "ms p95")


def main(args):
    """Print a table of the closed-loop metrics; optionally write them as JSON.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``cstrctl bench`` options.

    Returns
    -------
    int
        0.
    """
    run_config, plant = run_setup(args)
    config = select_scenarios(run_config, list(dict.fromkeys(args.scenarios)), "--scenarios")
    progress = sys.stderr.isatty()
    models = nnmpc_models(run_config, args.model) if "nnmpc" in args.controllers else {}
    factories = {}
    for name in args.controllers:
        factories.update(controllers(config, plant, models, name, METHODS))
    rows, out = [], {}
    for sc_name, sc in make_scenarios(config, plant).items():
        out[sc_name] = {}
        for label, factory in factories.items():
            if progress:
                print(f"{sc_name}: {label}", file=sys.stderr)
            metrics = run_closed_loop(plant, factory(), sc).metrics()
            out[sc_name][label] = metrics.to_dict()
            rows.append((sc_name, label, *(getattr(metrics, c) for c in _COLUMNS)))
    widths = [max(len(_HEADER[0]), *(len(r[0]) for r in rows)),
              max(len(_HEADER[1]), *(len(r[1]) for r in rows))]
    lines = [f"{_HEADER[0]:<{widths[0]}}  {_HEADER[1]:<{widths[1]}}  "
             + "  ".join(f"{h:>11}" for h in _HEADER[2:])]
    for row in rows:
        cells = [f"{v:>11d}" if isinstance(v, int) else f"{v:>11.4g}" for v in row[2:]]
        lines.append(f"{row[0]:<{widths[0]}}  {row[1]:<{widths[1]}}  " + "  ".join(cells))
    print("\n".join(lines))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"metadata": run_metadata(), "metrics": out}, f, indent=2)
        print(f"wrote {args.json}")
    return 0
