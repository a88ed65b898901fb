"""``cstrctl fit``: fit one of the run's NARX models (or a variant) to a saved record."""

from __future__ import annotations

import time
import warnings

from cstrctl._validate import check_int
from cstrctl.data import IODataset, decimate_io
from cstrctl.narx import NARXModel
from cstrctl.plant import CSTR
from cstrctl.validation import check_steady_states
from cstrctl.workflow import RunConfig, stages
from cstrctl.workflow.settings import MAX_CONTROL_FITS

__all__ = ["main"]

#: Options that change a NARXModel parameter of the preset.
_OPTIONS = (("hidden", "hidden_layer_size"), ("na", "n_output_lags"), ("nb", "n_input_lags"),
            ("nk", "input_delay"), ("loss", "loss"), ("horizon", "horizon"),
            ("multiple", "sample_time_multiple"), ("alpha", "alpha"),
            ("activation", "activation"), ("seed", "random_state"))


def main(args):
    """Fit, save, and print the errors on the training and test records.

    The preset is the run's model of that name (``RunConfig().models``), so ``--preset
    control`` fits the NNMPC's model as ``cstrctl run`` does: up to ``[models]
    control_fits`` times, until its steady states agree with MATLAB's plant's on the
    control region (``--fits 1`` fits once, for a record of another plant).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed ``cstrctl fit`` options.

    Returns
    -------
    int
        0.
    """
    config = RunConfig()
    params = dict(getattr(config.models, args.preset).params)
    for option, key in _OPTIONS:
        if getattr(args, option) is not None:
            params[key] = getattr(args, option)
    if args.early_stopping:
        params["early_stopping"] = True
    train = IODataset.load(args.data)
    model = NARXModel(**params)
    n_fits = check_int("--fits", args.fits, minimum=1, maximum=MAX_CONTROL_FITS) \
        if args.fits is not None else \
        config.models.control_fits if args.preset == "control" else 1
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if n_fits == 1:
            model.fit(train)
        else:
            model, check = _fit_until_at_rest(config, model, train, n_fits)
    fit_time = time.perf_counter() - t0
    model.save(args.out)
    if n_fits > 1:
        print(f"kept the fit from random_state {model.random_state} of up to {n_fits}: its "
              f"steady states on w1 {check.u[0]:.2f}-{check.u[-1]:.2f} l/s "
              + ("agree with the plant's" if check.verdict == "passed"
                 else "do not: " + "; ".join(check.problems())))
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


def _fit_until_at_rest(config, model, train, n_fits):
    """`model` fitted as the run fits its control model (up to `n_fits` times, until its
    steady states agree with the plant's: :func:`cstrctl.workflow.stages.fit_until_at_rest`)
    and the kept fit's check."""
    plant = CSTR(config.plant)
    grid = stages.operating_inputs(config, plant)
    model = stages.fit_until_at_rest(model, train, plant, grid, n_fits)
    return model, check_steady_states(model, plant, grid)
