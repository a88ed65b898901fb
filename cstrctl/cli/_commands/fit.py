"""``cstrctl fit``: fit one of the run's NARX models (or a variant) to a saved record."""

from __future__ import annotations

import time
import warnings

from cstrctl._validate import check_int
from cstrctl.cli._commands._setup import run_setup
from cstrctl.data import IODataset, decimate_io
from cstrctl.narx import NARXModel
from cstrctl.workflow import stages
from cstrctl.workflow.settings import MAX_CONTROL_FITS

__all__ = ["main"]

#: Options that change a NARXModel parameter of the preset.
_OPTIONS = (("hidden", "hidden_layer_size"), ("na", "n_output_lags"), ("nb", "n_input_lags"),
            ("nk", "input_delay"), ("loss", "loss"), ("horizon", "horizon"),
            ("multiple", "sample_time_multiple"), ("alpha", "alpha"),
            ("activation", "activation"), ("seed", "random_state"))


def main(args):
    """Fit, save, and print the errors on the training and test records.

    The preset is the run's model of that name (the ``[models.*]`` sections of
    ``--config``, ``--quick``), so ``--preset control`` fits the NNMPC's model as
    ``cstrctl run`` does: up to ``[models] control_fits`` times, until its steady states
    agree with the run's plant's on its control region (``--fits 1`` fits once: for a
    record of another plant than the configuration's).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``cstrctl fit`` options.

    Returns
    -------
    int
        0.
    """
    config, plant = run_setup(args)
    params = dict(getattr(config.models, args.preset).params)
    for option, key in _OPTIONS:
        if getattr(args, option) is not None:
            params[key] = getattr(args, option)
    if args.early_stopping:
        params["early_stopping"] = True
    train = IODataset.load(args.data)
    model = NARXModel(**params)
    n_fits = (check_int("--fits", args.fits, minimum=1, maximum=MAX_CONTROL_FITS)
              if args.fits is not None else
              config.models.control_fits if args.preset == "control" else 1)
    grid = stages.operating_inputs(config, plant) if n_fits > 1 else None
    selection = None
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if grid is None:
            model.fit(train)
        else:
            selection = stages.fit_until_at_rest(model, train, plant, grid, n_fits,
                                                 quiet=False)
            model = selection.model
    fit_time = time.perf_counter() - t0
    model.save(args.out)
    if selection is not None:
        print(_selection_line(selection, n_fits))
    res = model.optimize_result_
    na, nb = model.n_output_lags, model.n_input_lags
    print(f"NARX {na}+{nb} inputs, {model.hidden_layer_size} hidden ({model.activation}), "
          f"loss={model.loss}" + (f" (horizon {model.horizon})" if model.loss != "one_step"
                                  else "")
          + f", dt = {model.dt_:g} s ({model.sample_time_multiple} x {model.data_dt_:g} s)")
    fits = "" if selection is None else f" ({selection.n_fits} fits and their checks)"
    print(f"trained on {model.n_train_samples_} samples at dt_ in {fit_time:.2f} s{fits}; "
          + (f"LM: {res.n_iter} iterations, status {res.status}: {res.message}"
             if res is not None else "no LM refinement"))
    for message in dict.fromkeys(str(w.message) for w in caught):  # once each, every fit
        print(f"warning: {message}")
    records = [("train", train)] + [(path, IODataset.load(path)) for path in args.test]
    k = config.validation.k if args.k is None else args.k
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


def _selection_line(selection, n_fits):
    """Which fit :func:`~cstrctl.workflow.stages.fit_until_at_rest` kept, and why."""
    check = selection.check
    where = f"on w1 {check.u[0]:.2f}-{check.u[-1]:.2f} l/s"
    if check.verdict == "passed":
        return (f"fit {selection.n_fits} of at most {n_fits} (random_state "
                f"{selection.model.random_state}) rests where the plant does {where} "
                "(steady-state check passed)")
    return (f"none of {selection.n_fits} fits rests where the plant does {where}; kept the "
            f"first (random_state {selection.model.random_state}): "
            + "; ".join(check.problems()))
