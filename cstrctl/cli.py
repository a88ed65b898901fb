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


CONTROLLER_NAMES = ("nnmpc", "lmpc", "pi", "nmpc", "open-loop")
#: The presets of ``cstrctl.simulation.SCENARIOS`` (spelled out: building the parser
#: stays free of numpy and scipy imports).
SCENARIO_NAMES = ("matlab-demo", "steps", "disturbance", "near-peak", "falling-branch")


def _narx_model(path, progress):
    """The NNMPC's model: loaded from `path`, else fitted on the standard training record."""
    from cstrctl.narx import NARXModel

    if path is not None:
        return NARXModel.load(path)
    import warnings

    from sklearn.exceptions import ConvergenceWarning

    from cstrctl.data import IdentificationConfig, generate_identification_data

    if progress:
        print("fitting the paper's NARX model on 8000 samples (seed 0; --model skips this)",
              file=sys.stderr)
    train, _ = generate_identification_data(IdentificationConfig(n_samples=8000,
                                                                 seed=0)).split()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return NARXModel(random_state=0).fit(train)


def _factories_for(name, plant, model_path, methods, progress):
    """``{label: factory}`` for one controller name (nnmpc and nmpc: one per method)."""
    from cstrctl.controllers import OpenLoop, PIController

    if name == "pi":
        return {"PI (SIMC, tau_c=2 s)": lambda: PIController.simc(plant)}
    if name == "open-loop":
        return {"open loop": OpenLoop}
    if name == "lmpc":
        from cstrctl.controllers.lmpc import LinearMPC

        return {"linear MPC": lambda: LinearMPC(plant)}
    if name == "nmpc":
        from cstrctl.controllers.nmpc import IdealNMPC, NMPCConfig

        return {f"ideal NMPC ({m})": (lambda m=m: IdealNMPC(plant, NMPCConfig(method=m)))
                for m in methods}
    from cstrctl.controllers.nnmpc import NNMPC, NNMPCConfig

    model = _narx_model(model_path, progress)
    return {f"NNMPC ({m})": (lambda m=m: NNMPC(model, NNMPCConfig(method=m)))
            for m in methods}


def _controller_factories(names, plant, model_path, methods, progress):
    """``{label: factory}`` for the named controllers, skipping modules not yet there."""

    factories = {}
    for name in names:
        try:
            factories.update(_factories_for(name, plant, model_path, methods, progress))
        except ImportError as exc:  # a controller module that is not there yet
            print(f"skipping {name}: {exc}", file=sys.stderr)
    return factories


def _cmd_control(args):
    from cstrctl.plant import CSTR
    from cstrctl.simulation import run_closed_loop, scenario

    sc = scenario(args.scenario, seed=args.seed)
    plant = CSTR()
    methods = [args.method]
    factories = _controller_factories([args.controller], plant, args.model, methods,
                                      sys.stderr.isatty())
    if not factories:
        return 1
    (factory,) = factories.values()
    result = run_closed_loop(plant, factory(), sc)
    print(result.summary())
    if args.save:
        result.save(args.save)
        print(f"wrote {args.save}")
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        result.plot().savefig(args.plot)
        print(f"wrote {args.plot}")
    return 0


def _add_control_parser(subparsers):
    p = subparsers.add_parser("control", help="one controller on one closed-loop scenario; "
                                              "prints the metrics")
    p.add_argument("--scenario", default="steps",
                   choices=SCENARIO_NAMES,
                   help="scenario (steps)")
    p.add_argument("--controller", default="nnmpc", choices=CONTROLLER_NAMES,
                   help="controller (nnmpc)")
    p.add_argument("--model", metavar="MODEL.npz",
                   help="NARX model for nnmpc (NARXModel.save); fitted (about 10 s) if omitted")
    p.add_argument("--method", default="L-BFGS-B",
                   choices=["L-BFGS-B", "SLSQP", "trf", "gauss-newton", "matlab"],
                   help="optimiser of nnmpc and nmpc (L-BFGS-B)")
    p.add_argument("--seed", type=int, default=0, help="scenario seed (0)")
    p.add_argument("--save", metavar="FILE.npz", help="save the closed-loop record")
    p.add_argument("--plot", metavar="FILE.png", help="save the figure (png, pdf, svg)")
    p.set_defaults(func=_cmd_control)


def _cmd_bench(args):
    import json

    from cstrctl.controllers._cost import METHODS
    from cstrctl.plant import CSTR
    from cstrctl.simulation import run_closed_loop, scenario

    plant = CSTR()
    progress = sys.stderr.isatty()
    factories = _controller_factories(args.controllers, plant, args.model, METHODS,
                                      progress)
    columns = ("iae", "ise", "tv_u", "max_overshoot", "max_settling_time", "n_unsettled",
               "max_abs_offset", "time_on_bound", "n_failed", "solve_ms_median",
               "solve_ms_p95")
    header = ("scenario", "controller", "IAE", "ISE", "TV(u)", "overshoot %", "settling s",
              "unsettled", "max|offset|", "on bound s", "failed", "ms median", "ms p95")
    rows, out = [], {}
    for sc_name in args.scenarios:
        sc = scenario(sc_name)
        out[sc_name] = {}
        for label, factory in factories.items():
            if progress:
                print(f"{sc_name}: {label}", file=sys.stderr)
            metrics = run_closed_loop(plant, factory(), sc).metrics()
            out[sc_name][label] = metrics.to_dict()
            rows.append((sc_name, label, *(getattr(metrics, c) for c in columns)))
    widths = [max(len(header[0]), *(len(r[0]) for r in rows)),
              max(len(header[1]), *(len(r[1]) for r in rows))]
    lines = [f"{header[0]:<{widths[0]}}  {header[1]:<{widths[1]}}  "
             + "  ".join(f"{h:>11}" for h in header[2:])]
    for row in rows:
        cells = [f"{v:>11d}" if isinstance(v, int) else f"{v:>11.4g}" for v in row[2:]]
        lines.append(f"{row[0]:<{widths[0]}}  {row[1]:<{widths[1]}}  " + "  ".join(cells))
    print("\n".join(lines))
    if args.json:
        from cstrctl.workflow import run_metadata

        with open(args.json, "w") as f:
            json.dump({"metadata": run_metadata(), "metrics": out}, f, indent=2)
        print(f"wrote {args.json}")
    return 0


def _add_bench_parser(subparsers):
    p = subparsers.add_parser(
        "bench", help="every controller (and every MPC method): per-step solve time and "
                      "closed-loop metrics")
    p.add_argument("--scenarios", nargs="+", default=["steps"],
                   choices=SCENARIO_NAMES,
                   help="scenarios (steps)")
    p.add_argument("--controllers", nargs="+", default=list(CONTROLLER_NAMES),
                   choices=CONTROLLER_NAMES, help="controllers (all)")
    p.add_argument("--model", metavar="MODEL.npz",
                   help="NARX model for nnmpc; fitted (about 10 s) if omitted")
    p.add_argument("--json", metavar="FILE", help="also write the metrics as JSON")
    p.set_defaults(func=_cmd_bench)


def _cmd_validate(args):
    import json
    from pathlib import Path

    from cstrctl.data import IODataset
    from cstrctl.narx import NARXModel
    from cstrctl.validation import validate_model

    model = NARXModel.load(args.model)
    records = {}
    for path in args.data:
        name = Path(path).stem
        while name in records:
            name += "'"
        records[name] = IODataset.load(path)
    result = validate_model(model, records, k=args.k, max_lag=args.max_lag,
                            confidence=args.confidence, alpha=args.alpha)
    print(result.summary())
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"model": str(args.model), "data": list(map(str, args.data)),
                       **result.to_dict()}, fh, indent=2, allow_nan=False)
        print(f"wrote {args.json}")
    return 0


def _add_validate_parser(subparsers):
    p = subparsers.add_parser(
        "validate", help="fit statistics and Billings-Voon correlation tests of a NARX model")
    p.add_argument("--model", required=True, metavar="MODEL.npz",
                   help="NARX model written by NARXModel.save")
    p.add_argument("--data", required=True, nargs="+", metavar="FILE.npz",
                   help="one or more records written by `cstrctl data` (named by file)")
    p.add_argument("--k", type=int, default=7, help="k-step-ahead horizon, samples (7)")
    p.add_argument("--max-lag", type=int, default=25, help="largest correlation lag (25)")
    p.add_argument("--confidence", type=float, default=0.95,
                   help="confidence level of the band z/sqrt(N) (0.95)")
    p.add_argument("--alpha", type=float, default=0.05,
                   help="level of each test's verdict (0.05)")
    p.add_argument("--json", metavar="FILE", help="also write statistics and tests as JSON")
    p.set_defaults(func=_cmd_validate)


def _cmd_fit(args):
    import time
    import warnings

    from cstrctl.data import IODataset
    from cstrctl.narx import BEST_PARAMS, PAPER_PARAMS, NARXModel, decimate_io

    params = dict(PAPER_PARAMS if args.preset == "paper" else BEST_PARAMS)
    for key, value in (("hidden_layer_size", args.hidden), ("n_output_lags", args.na),
                       ("n_input_lags", args.nb), ("input_delay", args.nk),
                       ("loss", args.loss), ("horizon", args.horizon),
                       ("sample_time_multiple", args.multiple), ("alpha", args.alpha),
                       ("activation", args.activation)):
        if value is not None:
            params[key] = value
    if args.early_stopping:
        params["early_stopping"] = True
    train = IODataset.load(args.data)
    model = NARXModel(**params, random_state=args.seed)
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model.fit(train)
    fit_time = time.perf_counter() - t0
    model.save(args.out)
    res = model.optimize_result_
    na, nb = model.n_output_lags, model.n_input_lags
    print(f"NARX {na}+{nb} inputs, {model.hidden_layer_size} hidden ({model.activation}), "
          f"loss={model.loss}" + (f" (horizon {model.horizon})" if model.loss != "one_step"
                                  else "")
          + f", dt = {model.dt_:g} s ({model.sample_time_multiple} x {model.data_dt_:g} s)")
    print(f"trained on {model.n_train_samples_} samples at dt_ in {fit_time:.2f} s; "
          + (f"LM: {res.n_iter} iterations, status {res.status}: {res.message}"
             if res is not None else "no LM refinement"))
    for w in caught:
        print(f"warning: {w.message}")
    records = [("train", train)] + [(path, IODataset.load(path)) for path in args.test]
    k = args.k
    print(f"{'record':>24} {'one-step':>10} {f'{k}-step':>10} {'free run':>10} "
          f"{'persist 1':>10} {f'persist {k}':>10}   (NRMSE at dt_)")
    for name, ds in records:
        u, y = decimate_io(ds.u, ds.y, model.sample_time_multiple)
        sc = model.score_record(u, y, k=k)
        print(f"{name[-24:]:>24} {sc['one_step']:>10.4f} {sc['k_step']:>10.4f} "
              f"{sc['free_run']:>10.4f} {sc['persistence_one_step']:>10.4f} "
              f"{sc['persistence_k_step']:>10.4f}")
    print(f"wrote {args.out}")
    return 0


def _add_fit_parser(subparsers):
    from cstrctl.narx import LOSSES

    p = subparsers.add_parser(
        "fit", help="fit a NARX model (MLPRegressor + Levenberg-Marquardt) to a record")
    p.add_argument("--data", required=True, metavar="FILE.npz",
                   help="training record written by `cstrctl data`")
    p.add_argument("--out", required=True, metavar="MODEL.npz", help="model file to write")
    p.add_argument("--preset", choices=["paper", "best"], default="paper",
                   help="paper: 4-7-1 one-step LM at the data's dt; best: the best recipe "
                        "found (see cstrctl.narx.BEST_PARAMS) (paper)")
    p.add_argument("--hidden", type=int, help="hidden units")
    p.add_argument("--na", type=int, help="output lags")
    p.add_argument("--nb", type=int, help="input lags")
    p.add_argument("--nk", type=int, help="input delay")
    p.add_argument("--activation", choices=["tanh", "logistic"], help="hidden activation")
    p.add_argument("--loss", choices=list(LOSSES), help="training loss")
    p.add_argument("--horizon", type=int, help="window length of the multi-step losses")
    p.add_argument("--multiple", type=int,
                   help="model sample time as a multiple of the data's")
    p.add_argument("--alpha", type=float, help="weight decay")
    p.add_argument("--early-stopping", action="store_true",
                   help="stop on the last 25%% of the record as a validation block")
    p.add_argument("--seed", type=int, default=0, help="random_state of the network (0)")
    p.add_argument("--k", type=int, default=7, help="k of the k-step error in the summary (7)")
    p.add_argument("--test", nargs="*", default=[], metavar="FILE.npz",
                   help="records to score the model on, besides the training record")
    p.set_defaults(func=_cmd_fit)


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
    _add_control_parser(subparsers)
    _add_bench_parser(subparsers)
    _add_validate_parser(subparsers)
    _add_fit_parser(subparsers)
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
