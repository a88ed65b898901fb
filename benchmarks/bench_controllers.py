"""Per-step solve time and closed-loop figures of the model-predictive controllers.

For the ideal NMPC and the NNMPC under every optimisation method, and for the linear MPC,
runs the closed loop on each scenario (``cstrctl.simulation.run_closed_loop``, exact
plant) and prints the controller's per-step time (median, p95, from ``StepInfo``) with
IAE, TV(u), the largest segment-end offset and the failed steps. Also times one
``predict_horizon`` call of the NARX model, the floor of an NNMPC step.

Run from the repository root::

    python benchmarks/bench_controllers.py                       # fits the paper's model
    python benchmarks/bench_controllers.py --model narx.npz      # a saved NARXModel
    python benchmarks/bench_controllers.py --scenarios steps --bias none parallel

Timings depend on the machine's load: BLAS is limited to one thread inside the
controllers, but other processes on the same cores still stretch the medians.
"""

from __future__ import annotations

import argparse
import platform
import time
import warnings

import numpy as np

from cstrctl import CSTR, __version__
from cstrctl._constants import BIAS_CORRECTIONS, METHODS
from cstrctl.controllers import (
    NNMPC,
    IdealNMPC,
    LinearMPC,
    NMPCConfig,
    NNMPCConfig,
)
from cstrctl.simulation import run_closed_loop, scenario


def load_model(path, loss):
    from cstrctl.narx import NARXModel

    if path:
        return NARXModel.load(path)
    from sklearn.exceptions import ConvergenceWarning

    from cstrctl.data import IdentificationConfig, generate_identification_data

    data = generate_identification_data(IdentificationConfig())  # MATLAB's record
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return NARXModel(loss=loss, random_state=0).fit(data)


def time_predict(model, repeats=2000):
    n_u = int(getattr(model, "n_input_history_", 2))
    y, uf = np.array([21.0, 21.1]), np.linspace(0.5, 2.0, 7)
    u = np.linspace(1.0, 1.1, max(n_u, 2))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        model.predict_horizon(y, u, uf)
        times.append(time.perf_counter() - start)
    return 1e6 * float(np.median(times))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", help="a saved NARXModel (.npz); fitted when omitted")
    parser.add_argument("--loss", default="k_step",
                        help="training loss of the fitted model (default: k_step)")
    parser.add_argument("--scenarios", nargs="+", default=["steps", "matlab-demo",
                                                             "near-peak"])
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--bias", nargs="+", default=["none"], choices=BIAS_CORRECTIONS,
                        help=f"NNMPC bias corrections to run ({', '.join(BIAS_CORRECTIONS)})")
    args = parser.parse_args(argv)

    plant = CSTR()
    t0 = time.perf_counter()
    model = load_model(args.model, args.loss)
    print(f"cstrctl {__version__}, Python {platform.python_version()}, "
          f"{platform.machine()}; model ready in {time.perf_counter() - t0:.1f} s")
    print(f"NARX predict_horizon (N=7): median {time_predict(model):.1f} us per call\n")

    factories = {}
    for m in args.methods:
        factories[f"ideal NMPC ({m})"] = lambda m=m: IdealNMPC(plant, NMPCConfig(method=m))
    factories["linear MPC"] = lambda: LinearMPC(plant)
    for b in args.bias:
        for m in args.methods:
            factories[f"NNMPC ({m}, bias {b})"] = (
                lambda m=m, b=b: NNMPC(model, NNMPCConfig(method=m, bias_correction=b)))

    header = (f"{'controller':34s} {'median ms':>9s} {'p95 ms':>7s} {'IAE':>8s} "
              f"{'TV(u)':>7s} {'max|off|':>8s} {'failed':>6s}")
    for name in args.scenarios:
        sc = scenario(name)
        print(f"scenario {name!r} ({sc.n_samples} samples)")
        print(header)
        ideal_iae = None
        for label, make in factories.items():
            res = run_closed_loop(plant, make(), sc, label=label)
            met = res.metrics()
            if ideal_iae is None:
                ideal_iae = met.iae
            ratio = met.iae / ideal_iae
            print(f"{label:34s} {met.solve_ms_median:9.3f} {met.solve_ms_p95:7.3f} "
                  f"{met.iae:8.3f} {met.tv_u:7.2f} {met.max_abs_offset:8.4f} "
                  f"{met.n_failed:6d}   IAE/ideal {ratio:.4f}")
        print()


if __name__ == "__main__":
    main()
