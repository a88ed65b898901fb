"""Benchmark of cstrctl.narx: fit times and the NRMSE table on the standard test record.

Run:  python benchmarks/bench_narx.py [--repeats 3] [--skip-best]

Training: the paper's record (MATLAB's 8000 samples, ``IdentificationConfig()``) for the
paper's 4-7-1 model (cstrctl.narx.PAPER_PARAMS), and the best recipe's own data
(cstrctl.narx.BEST_DATA) for the best model. Test: the 2000-sample record of seed 1.
NRMSE = RMSE / std(y_test), each at the model's own sample time (the test record is
resampled with decimate_io for a coarser model), with the persistence baseline
yhat(t) = y(t-k) at the same sample time.

Each record starts at the steady state of w1 = 1, so its pre-history is known: a model
with a long input memory (the best model remembers 32 samples of 5 s) is scored twice,
on the record as it is (free run from sample max_lag_ on: the first max_lag_ outputs are
initial conditions) and on the record with max_lag_ samples of that steady state
prepended (u = 1, y = y[0]), which scores every sample of the record. A 20000-sample
record of seed 3 (4000 s) gives steadier figures than the 400-s standard record.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from _timing import median_time
from sklearn.exceptions import ConvergenceWarning

from cstrctl.data import IdentificationConfig, decimate_io, generate_identification_data
from cstrctl.narx import (
    BEST_DATA,
    BEST_PARAMS,
    PAPER_PARAMS,
    NARXModel,
    NARXRegressor,
    lag_embed,
    nrmse,
)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--skip-best", action="store_true", help="only the paper model")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", ConvergenceWarning)

    train = generate_identification_data(IdentificationConfig())  # MATLAB's record
    test = generate_identification_data(IdentificationConfig(n_samples=2000, seed=1))
    p = PAPER_PARAMS
    X, t = lag_embed(train.u, train.y, n_output_lags=p["n_output_lags"],
                     n_input_lags=p["n_input_lags"], input_delay=p["input_delay"])
    paper_net = f"{X.shape[1]}-{p['hidden_layer_size']}-1"

    def regressor(max_nfev):
        return NARXRegressor(p["hidden_layer_size"], activation=p["activation"],
                             max_nfev=max_nfev, random_state=0)

    print("fit times (median of", args.repeats, "repeats)")
    t_mlp, _, _ = median_time(lambda: regressor(0).fit(X, t), args.repeats)
    t_all, _, reg = median_time(lambda: regressor(p["max_nfev"]).fit(X, t), args.repeats)
    res = reg.optimize_result_
    print(f"  {paper_net} on {train.n_samples} samples: MLPRegressor init {t_mlp:.2f} s, "
          f"+ LM {t_all - t_mlp:.2f} s ({res.nfev} evaluations, {res.n_iter} Jacobians) "
          f"= {t_all:.2f} s")
    t_paper, _, paper = median_time(
        lambda: NARXModel(**PAPER_PARAMS, random_state=0).fit(train), args.repeats)
    print(f"  NARXModel paper preset: {t_paper:.2f} s")
    loss = p["loss"].replace("_", "-")
    models = [(f"paper {paper_net}, {loss} LM, dt {paper.dt_:g} s, "
               f"{train.n_samples} samples", paper)]
    if not args.skip_best:
        t0 = time.perf_counter()
        big = generate_identification_data(IdentificationConfig(**BEST_DATA))
        t_data = time.perf_counter() - t0
        t_best, _, best = median_time(
            lambda: NARXModel(**BEST_PARAMS, random_state=0).fit(big), args.repeats)
        print(f"  best preset: data ({big.n_samples} samples) {t_data:.2f} s, "
              f"fit {t_best:.2f} s")
        na, nb = BEST_PARAMS["n_output_lags"], BEST_PARAMS["n_input_lags"]
        models.append((f"best {na + nb}-{BEST_PARAMS['hidden_layer_size']}-1, "
                       f"{BEST_PARAMS['loss']}, dt {best.dt_:g} s, {big.n_samples} samples",
                       best))

    long_test = generate_identification_data(IdentificationConfig(n_samples=20000, seed=3))
    k = 7
    for title, record, padded in (
            ("the 2000-sample seed-1 test record", test, False),
            ("the seed-1 test record with its steady pre-history", test, True),
            ("a 20000-sample seed-3 record with its steady pre-history", long_test, True)):
        print(f"\nNRMSE on {title} (k = {k} steps of the model's dt)")
        print(f"  {'model':<58} {'one-step':>9} {f'{k}-step':>9} {'free run':>9}")
        for name, model in models:
            sc = _scores(model, record, k, padded)
            print(f"  {name:<58} {sc['one_step']:>9.4f} {sc['k_step']:>9.4f} "
                  f"{sc['free_run']:>9.4f}")
            print(f"  {'  persistence at dt ' + format(model.dt_, 'g') + ' s':<58} "
                  f"{sc['persistence_one_step']:>9.4f} {sc['persistence_k_step']:>9.4f}")
            print(f"  {'  ratio k-step / persistence k-step':<58} {'':>9} "
                  f"{sc['k_step'] / sc['persistence_k_step']:>9.4f}")


def _scores(model, record, k, padded):
    u, y = decimate_io(record.u, record.y, model.sample_time_multiple)
    if padded:
        n = model.max_lag_ + k
        u, y = np.r_[np.full(n, 1.0), u], np.r_[np.full(n, y[0]), y]
        m = n  # score the record's own samples only
        return {"one_step": nrmse(y, model.predict_one_step(u, y), m),
                "k_step": nrmse(y, model.predict_k_step(u, y, k), m),
                "free_run": nrmse(y, model.simulate(u, y[:model.max_lag_]), m),
                "persistence_one_step": nrmse(y, np.r_[y[:1], y[:-1]], m),
                "persistence_k_step": nrmse(y, np.r_[y[:k], y[:-k]], m)}
    return model.score_record(u, y, k=k)


if __name__ == "__main__":
    main()
