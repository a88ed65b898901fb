"""``cstrctl control``: one controller on one scenario, set up as ``cstrctl run`` does."""

from __future__ import annotations

from cstrctl.cli._commands._setup import (
    controllers,
    nnmpc_models,
    run_setup,
    select_scenarios,
)
from cstrctl.simulation import run_closed_loop
from cstrctl.workflow import make_scenarios

__all__ = ["main"]


def main(args):
    """Run the controller on the scenario; print, save and draw the closed loop.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``cstrctl control`` options.

    Returns
    -------
    int
        0.
    """
    run_config, plant = run_setup(args)
    config = select_scenarios(run_config, [args.scenario], "--scenario")
    scenarios = {} if args.seed is None else {"seed": args.seed}
    methods = {} if args.method is None else {"nnmpc": {"method": args.method},
                                              "nmpc": {"method": args.method}}
    config = config.replace(scenarios=scenarios, **methods)
    method = {"nnmpc": config.nnmpc.method, "nmpc": config.nmpc.method}.get(args.controller)
    models = nnmpc_models(run_config, args.model) if args.controller == "nnmpc" else {}
    (factory,) = controllers(config, plant, models, args.controller, [method]).values()
    result = run_closed_loop(plant, factory(), make_scenarios(config, plant)[args.scenario])
    print(result.summary())
    if args.save:
        result.save(args.save)
        print(f"wrote {args.save}")
    if args.plot:
        import matplotlib  # matplotlib only when drawing

        matplotlib.use("Agg")
        result.plot().savefig(args.plot)
        print(f"wrote {args.plot}")
    return 0
