"""The NNMPC's noise-robust estimate (issue 14 item 2): its variants against the linear MPC.

Runs the noisy nominal scenarios (``noise_scenarios`` of ``disturbance`` and ``steps``,
sigma 0.01, 0.02, 0.05, seeds 0-2 by default) for the linear MPC and NNMPC variants on the
default control model (``cstrctl.narx.fit_control_model`` with one BLAS thread, as the
tests and ``cstrctl run`` fit it; cached as ``.npz``, benchmarks/_control_model.py), and
prints one row per scenario x sigma x seed x controller: IAE, TV(u), failed steps and
their ratios to the linear MPC's, then per scenario x sigma the mean over the seeds and
whether the targets hold (TV(u) <= 1.2x and IAE <= 1x the linear MPC's, no failed step).
``--nominal`` adds the noise-free ``steps``, ``matlab-demo``, ``near-peak`` and
``falling-branch`` runs with the ideal NMPC (IAE ratio, peak overshoot; the
``disturbance`` preset is itself noisy, sigma 0.02).

Measured (tank control model, seeds 0-9, mean; ``--seeds 0 1 2 3 4 5 6 7 8 9``): the
default ``'kalman'`` misses IAE on disturbance 0.01 (1.200x) and steps 0.01 / 0.02
(1.003x, 1.001x); ``'input-kalman'`` meets every cell but steps 0.01 (47.597 vs 47.573)
and 0.02 (47.851 vs 47.848), at TV(u) 0.72-0.87x; ``input-kalman,rho=0.5`` meets all 18.

Variants (``--controllers``): a ``bias_correction`` (``kalman``, ``input-kalman``,
``parallel``, ``none``) followed by comma-separated settings:

- ``r=sigma``: ``measurement_noise`` set to the scenario's sigma^2 (else its default
  4e-4); ``r=<value>`` a fixed variance.
- ``qw=<value>``, ``qd=<value>``, ``qs=<value>``: ``input_disturbance_noise``,
  ``disturbance_noise``, ``state_noise``.
- ``tu=<value>``: ``input_disturbance_time`` (s).
- ``rho=<x>``: the move penalty ``rho`` scaled by ``x``.

Run from the repository root (a few minutes per variant on a loaded machine)::

    nice python benchmarks/bench_noise.py
    python benchmarks/bench_noise.py --controllers kalman kalman,r=sigma --seeds 0 1 2 3 4
    python benchmarks/bench_noise.py --nominal --controllers kalman input-kalman
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import numpy as np
from _control_model import cached_control_model

from cstrctl import CSTR, __version__
from cstrctl.controllers import NNMPC, IdealNMPC, LinearMPC, NNMPCConfig
from cstrctl.scenarios import NOISE_LEVELS, noise_scenarios, scenario
from cstrctl.simulation import run_closed_loop

BASES = ("disturbance", "steps")
NOMINAL = ("steps", "matlab-demo", "near-peak", "falling-branch")
#: The NNMPC's default move penalty (``MPCConfig.rho``).
RHO = NNMPCConfig().rho


#: The variants' settings: their NNMPCConfig field.
SETTINGS = {"r": "measurement_noise", "qw": "input_disturbance_noise",
            "qd": "disturbance_noise", "qs": "state_noise", "rho": "rho",
            "tu": "input_disturbance_time"}


def variant_config(name, sigma):
    """The NNMPCConfig of variant `name` at the noise level `sigma` (mol/l)."""
    mode, *settings = name.split(",")
    kw = {}
    for setting in settings:
        key, value = setting.split("=")
        if key == "r" and value == "sigma":
            if sigma > 0:
                kw["measurement_noise"] = sigma ** 2
        elif key == "rho":
            kw["rho"] = RHO * float(value)
        else:
            kw[SETTINGS[key]] = float(value)
    return NNMPCConfig(bias_correction=mode, **kw)


def maker(name, model, sigma):
    """A factory of the controller `name` at noise level `sigma`."""
    if name == "lmpc":
        return LinearMPC
    if name == "nmpc":
        return IdealNMPC
    config = variant_config(name, sigma)
    return lambda: NNMPC(model, config)


def metrics(make, sc):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run_closed_loop(CSTR(), make(), sc).metrics()


def noisy_table(names, model, bases, levels, seeds):
    """Per-seed rows and per-level means with the targets' verdicts."""
    print(f"{'scenario':<12} {'sigma':>5} {'seed':>4} {'controller':<24} {'IAE':>8} "
          f"{'TV(u)':>8} {'fail':>4} {'IAE/lmpc':>8} {'TV/lmpc':>8}")
    summary = []
    for base in bases:
        for sigma in levels:
            per = {name: [] for name in names}
            for sc, seed in zip(noise_scenarios(base, levels=(sigma,), seeds=seeds), seeds,
                                strict=True):
                ref = metrics(LinearMPC, sc)
                per.setdefault("lmpc", []).append(ref)
                for name in names:
                    m = ref if name == "lmpc" else metrics(maker(name, model, sigma), sc)
                    if name != "lmpc":
                        per[name].append(m)
                    print(f"{base:<12} {sigma:>5g} {seed:>4d} {name:<24} {m.iae:>8.3f} "
                          f"{m.tv_u:>8.2f} {m.n_failed:>4d} {m.iae / ref.iae:>8.3f} "
                          f"{m.tv_u / ref.tv_u:>8.3f}", flush=True)
            summary.append((base, sigma, per))
    print(f"\n# mean over seeds {list(seeds)}; targets: IAE <= lmpc, TV(u) <= 1.2 lmpc, "
          f"no failed step")
    print(f"{'scenario':<12} {'sigma':>5} {'controller':<24} {'IAE':>8} {'TV(u)':>8} "
          f"{'fail':>4} {'IAE/lmpc':>8} {'TV/lmpc':>8} {'met':>5}")
    for base, sigma, per in summary:
        iae_l = np.mean([m.iae for m in per["lmpc"]])
        tv_l = np.mean([m.tv_u for m in per["lmpc"]])
        for name in names:
            iae = np.mean([m.iae for m in per[name]])
            tv = np.mean([m.tv_u for m in per[name]])
            fail = sum(m.n_failed for m in per[name])
            met = int(iae <= iae_l) + int(tv <= 1.2 * tv_l) + int(fail == 0)
            print(f"{base:<12} {sigma:>5g} {name:<24} {iae:>8.3f} {tv:>8.2f} {fail:>4d} "
                  f"{iae / iae_l:>8.3f} {tv / tv_l:>8.3f} {met:>3d}/3", flush=True)


def nominal_table(names, model):
    """Noise-free IAE against the ideal NMPC and the peak overshoot."""
    print(f"\n{'scenario':<12} {'controller':<24} {'IAE':>8} {'IAE/nmpc':>8} "
          f"{'overshoot%':>10} {'fail':>4}")
    for base in NOMINAL:
        sc = scenario(base)
        ideal = metrics(IdealNMPC, sc)
        for name in ("nmpc", "lmpc", *[n for n in names if n != "lmpc"]):
            m = ideal if name == "nmpc" else metrics(maker(name, model, 0.0), sc)
            print(f"{base:<12} {name:<24} {m.iae:>8.3f} {m.iae / ideal.iae:>8.3f} "
                  f"{m.max_overshoot:>10.2f} {m.n_failed:>4d}", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", nargs="+",
                        default=["kalman", "kalman,r=sigma", "input-kalman",
                                 "input-kalman,r=sigma"],
                        help="NNMPC variants (see the module docstring); lmpc is always run")
    parser.add_argument("--bases", nargs="+", default=list(BASES), choices=BASES)
    parser.add_argument("--noise", nargs="+", type=float, default=list(NOISE_LEVELS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--model", type=Path, default=None,
                        help="a saved control model (.npz); default: the control model, "
                             "fitted once and cached (benchmarks/_control_model.py)")
    parser.add_argument("--nominal", action="store_true",
                        help="also the noise-free steps / matlab-demo / near-peak runs")
    parser.add_argument("--skip-noisy", action="store_true")
    args = parser.parse_args(argv)
    model = cached_control_model(args.model)
    print(f"# cstrctl {__version__}, numpy {np.__version__}; model "
          f"{args.model or 'the control model (cached, benchmarks/_control_model.py)'}")
    names = ["lmpc", *[n for n in args.controllers if n != "lmpc"]]
    if not args.skip_noisy:
        noisy_table(names, model, args.bases, args.noise, args.seeds)
    if args.nominal:
        nominal_table(names, model)


if __name__ == "__main__":
    main()
