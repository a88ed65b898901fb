"""The control model over data seeds and settings (issue 10, items 1-2): does it simulate,
and is its NNMPC within 1-2 % of the ideal NMPC?

For each recipe, setting (the default run, ``--quick``) and data seed ``s``: the run's
records with ``data.seed = s`` and ``control_data.seed = 10 + 2 s``
(:func:`cstrctl.workflow.stages.control_records`: the identification record and the
long-hold record as two segments), the model fitted on them, scored on the run's test
record (seed 1: free-run NRMSE, 7-step NRMSE and its ratio to persistence's) and put in
the run's NNMPC on ``steps`` and ``matlab-demo`` (IAE, gap to the ideal NMPC of the same
setting), once per output estimate of ``--bias-corrections``
(:attr:`cstrctl.controllers.NNMPCConfig.bias_correction`; the run's default unless
told), each model fitted once for all of them (issue 10 item 2, issue 14 item 5: how much
of the gap is the estimate's), and its steady-state check on the run's inputs
(:func:`cstrctl.validation.check_steady_states`: pass, or where the slope of its map has
the wrong sign). Each model is fitted as the run fits its control model: up to ``[models]
control_fits`` times from the seed up until one passes that check (``--fits 1``: once);
the ``init`` column is the ``random_state`` kept. ``--scenarios`` adds ``near-peak`` or
``disturbance`` (its measurement noise, std 0.02 mol/l, is the preset's) and ``--tv``
prints TV(u) too.
Recipes: ``control`` = the workflow's ``[models.control]`` (:data:`cstrctl.narx.CONTROL_PARAMS`,
the tank-filter input memory :data:`cstrctl.narx.TANK_PARAMS`), ``blocks`` =
:data:`cstrctl.narx.BLOCK_PARAMS` (input block means, the default before the tank),
``filters`` = :data:`cstrctl.narx.FILTER_PARAMS`, ``focus`` = :data:`cstrctl.narx.FOCUS_PARAMS`.

Run from the repository root (one row is one fit, 20-200 s on a loaded 2-core machine)::

    nice python benchmarks/bench_control_model.py              # control and blocks recipes
    nice python benchmarks/bench_control_model.py --recipes filters --settings default \\
        --seeds 0 1 --hold-max 500
    nice python benchmarks/bench_control_model.py --recipes control --settings quick \\
        --bias-corrections kalman none parallel --scenarios steps disturbance --tv
    nice python benchmarks/bench_control_model.py --recipes focus --params '{"n_init": 3}'
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

import numpy as np
from threadpoolctl import threadpool_limits

from cstrctl import CSTR
from cstrctl._constants import BIAS_CORRECTIONS
from cstrctl._constants import SCENARIOS as ALL_SCENARIOS
from cstrctl.controllers import NNMPCConfig, ReachabilityWarning
from cstrctl.narx import BLOCK_PARAMS, FILTER_PARAMS, FOCUS_PARAMS, NARXModel
from cstrctl.simulation import run_closed_loop
from cstrctl.workflow import RunConfig
from cstrctl.workflow.stages import (
    control_records,
    fit_until_at_rest,
    make_controllers,
    make_record,
    make_scenarios,
    operating_inputs,
)

SCENARIOS = ("steps", "matlab-demo")

#: The NNMPC's estimate in the run.
DEFAULT_ESTIMATE = NNMPCConfig().bias_correction

#: The presets a recipe names besides ``control`` (the run's own).
RECIPES = {"blocks": BLOCK_PARAMS, "filters": FILTER_PARAMS, "focus": FOCUS_PARAMS}


def recipe_params(config, recipe):
    """NARXModel parameters of a recipe in a run's configuration."""
    if recipe == "control":
        return dict(config.models.control.params)
    # the run's seed of the control model's initial weights (the presets have none)
    return {**RECIPES[recipe],
            "random_state": config.models.control.params.get("random_state", 0)}


def run_row(config, recipe, plant, ideal, overrides=None, estimates=(DEFAULT_ESTIMATE,),
            names=SCENARIOS):
    """Fit and score one configuration's model once, then close the loop with each output
    estimate in `estimates` on each scenario of `names`; returns the row's figures
    (``row[estimate][scenario] = (IAE, gap %, failed steps, TV(u))``)."""
    data = make_record(config, "data")
    train, _ = control_records(config, data)
    test = make_record(config, "test_data")
    start = time.perf_counter()
    cpu = time.process_time()
    grid = operating_inputs(config, plant)
    # one BLAS thread, as the run fits it (the weights follow the round-off of threaded
    # sums), and as many fits as the run tries until one rests where the plant does
    with warnings.catch_warnings(), threadpool_limits(1):
        warnings.simplefilter("ignore")
        model, check, _ = fit_until_at_rest(
            NARXModel(**{**recipe_params(config, recipe), **(overrides or {})}), train,
            plant, grid, config.models.control_fits)
    row = {"fit_s": time.perf_counter() - start, "fit_cpu": time.process_time() - cpu,
           "random_state": model.random_state}
    s = model.score_record(np.ravel(test.u), np.ravel(test.y), k=7)
    row.update(free=s["free_run"], k7=s["k_step"], ratio=s["k_step"] / s["persistence_k_step"])
    row["steady"] = "pass" if check.verdict == "passed" else "FAIL " + " ".join(
        f"{a:.2f}-{b:.2f}" for a, b in check.wrong_sign) + (
        f" {check.missing.size} unstable" if check.missing.size else "")
    scenarios = make_scenarios(config.replace(scenarios={"names": list(names)}), plant)
    for estimate in estimates:
        # the estimate goes through the run's [nnmpc] section, as a TOML file would set it
        run = config.replace(nnmpc={"bias_correction": estimate})
        factory = make_controllers(run, plant, {run.models.nnmpc: model})["nnmpc"]
        row[estimate] = {}
        for name in names:
            m = run_closed_loop(plant, factory(), scenarios[name]).metrics()
            row[estimate][name] = (m.iae, 100.0 * (m.iae / ideal[name] - 1.0),
                                   int(m.n_failed), m.tv_u)
    return row


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--recipes", nargs="+", default=["control", "blocks"],
                        choices=["control", *RECIPES])
    parser.add_argument("--settings", nargs="+", default=["default", "quick"],
                        choices=["default", "quick"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--hold-max", type=float, default=None,
                        help="longest hold of the long-hold records (s; the run's: 100)")
    parser.add_argument("--long-hold-samples", type=int, default=None,
                        help="samples of the long-hold record (the setting's unless told)")
    parser.add_argument("--params", type=json.loads, default=None,
                        help="NARXModel parameters over the recipe's, as a JSON object")
    parser.add_argument("--bias-corrections", nargs="+", default=[DEFAULT_ESTIMATE],
                        choices=list(BIAS_CORRECTIONS),
                        help=f"the NNMPC's output estimates, one row each (default: "
                             f"{DEFAULT_ESTIMATE}, the run's)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS),
                        choices=list(ALL_SCENARIOS))
    parser.add_argument("--tv", action="store_true", help="print TV(u) in each scenario")
    parser.add_argument("--fits", type=int, default=None,
                        help="fits of each model at most until its steady states pass "
                             "(the run's [models] control_fits unless told; 1: once)")
    args = parser.parse_args(argv)
    # the NNMPC's guard limits matlab-demo's first setpoint every row: the run says so once
    warnings.simplefilter("ignore", ReachabilityWarning)
    names = tuple(args.scenarios)
    plant = CSTR()
    tv_head = ", TV" if args.tv else ""
    print("recipe   setting  seed  estimate  init  fit s (cpu)  free-run  7-step (/pers)   "
          + "   ".join(f"{n} IAE (gap %{tv_head})" for n in names)
          + "   steady states (wrong slope on w1)", flush=True)
    for setting in args.settings:
        base = RunConfig() if setting == "default" else RunConfig().quick()
        scenarios = make_scenarios(base.replace(scenarios={"names": list(names)}), plant)
        ideal = {name: run_closed_loop(plant, make_controllers(base, plant, {})["nmpc"](),
                                       scenarios[name]).metrics().iae for name in names}
        print(f"ideal NMPC, {setting}: " + ", ".join(f"{n} {v:.3f}" for n, v in ideal.items()),
              flush=True)
        for recipe in args.recipes:
            for seed in args.seeds:
                long_hold = {"seed": 10 + 2 * seed}
                if args.hold_max is not None:
                    long_hold["hold_max"] = args.hold_max
                if args.long_hold_samples is not None:
                    long_hold["n_samples"] = args.long_hold_samples
                config = base.replace(data={"seed": seed}, control_data=long_hold)
                if args.fits is not None:
                    config = config.replace(models={"control_fits": args.fits})
                r = run_row(config, recipe, plant, ideal, args.params, args.bias_corrections,
                            names)
                for estimate in args.bias_corrections:
                    e = r[estimate]
                    cl = "   ".join(
                        f"{e[n][0]:8.3f} ({e[n][1]:+6.2f}"
                        + (f", TV {e[n][3]:.1f}" if args.tv else "")
                        + (f", fail {e[n][2]})" if e[n][2] else ")") for n in names)
                    print(f"{recipe:8} {setting:8} {seed:4d}  {estimate:8}  "
                          f"{r['random_state']!s:>4}  {r['fit_s']:5.1f}"
                          f" ({r['fit_cpu']:4.0f})  {r['free']:8.4f}  {r['k7']:.4f}"
                          f" ({r['ratio']:.3f})   {cl}   {r['steady']}", flush=True)


if __name__ == "__main__":
    main()
