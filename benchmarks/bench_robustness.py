"""Where every controller stands on plant mismatch and measurement noise.

Runs the mismatch scenarios of docs/design.md section 3 (``mismatch_scenario``: setpoints
21.0, just below the TRUE peak, 20.0, 21.5, 20.5, each held 200 s, on a simulated plant
whose parameters are off the nominal ones the controllers were built on) at several noise
levels, for the paper-free controllers (SIMC PI, linear MPC, ideal NMPC: nominal model,
true state) and the NNMPC on the control model (``cstrctl.narx.fit_control_model`` on the
default records, fitted once and cached as ``.npz``, benchmarks/_control_model.py) with
its default estimate (``'input-kalman'``; ``nnmpc-input`` names it explicitly), with the
input disturbance decaying in 10 or 30 s (``nnmpc-input-10``, ``-30``), with
``'parallel'`` and with ``'none'`` (the default before issue 14).
Prints one row per scenario x noise x controller: IAE, IAE at reachable setpoints
(``iae_reachable``), TV(u), the worst offset at
reachable setpoints, the reachable segments that end with the input on a bound (pinned),
the largest settling time at reachable setpoints (inf: one never settles), the
unreachable setpoints, failed steps, the median ms per step and the steps whose setpoint
the peak guard limited (``peak_margin``, on by default in every MPC: in the linear and
the ideal MPC gated by the loop's evidence of being at or past the peak, ``PeakEvidence``;
``lmpc-ungated`` and ``nmpc-ungated`` are the guard without the gate, as it was before;
for the PI the steps whose input its guard capped; ``--no-guard`` turns every guard
off, ``*-noguard`` one controller's). A second table runs the noisy nominal scenarios
(``noise_scenarios`` of ``disturbance`` and ``steps``, sigma 0.01, 0.02, 0.05, seeds
0-2) and prints, per scenario and level, the mean over the seeds and the NNMPC / linear
MPC ratios of IAE and TV(u).

Run from the repository root (it takes several minutes on a loaded machine)::

    nice python benchmarks/bench_robustness.py
    python benchmarks/bench_robustness.py --controllers pi lmpc --noise 0 --hold 100
    python benchmarks/bench_robustness.py --model /tmp/my-control-model.npz
    python benchmarks/bench_robustness.py --no-guard --controllers pi lmpc nmpc nnmpc-none

Timings depend on the machine's load; the controllers' numbers do not.
"""

from __future__ import annotations

import argparse
import math
import platform
import warnings
from pathlib import Path

import numpy as np
from _control_model import cached_control_model

from cstrctl import CSTR, __version__
from cstrctl.controllers import (
    NNMPC,
    IdealNMPC,
    LinearMPC,
    LinearMPCConfig,
    NMPCConfig,
    NNMPCConfig,
    PIController,
)
from cstrctl.controllers._reachable import ReachabilityWarning
from cstrctl.scenarios import (
    MISMATCH_HOLD,
    NOISE_LEVELS,
    mismatch_label,
    mismatch_scenario,
    noise_scenarios,
)
from cstrctl.simulation import run_closed_loop

#: The benchmark's mismatch family: nominal, single factors that move the peak down or
#: up, three that make 21.0 unreachable (k2 x0.8, Cb1 x0.9, x0.8) and three combined ones
#: (the first of them puts the peak at 16.4 with w1 1.04, far below the nominal model's).
MISMATCHES = (
    {},
    {"k1": 1.1},
    {"w2": 1.2},
    {"k2": 0.9},
    {"k2": 0.8},
    {"k2": 1.2},
    {"Cb1": 1.1},
    {"Cb1": 0.9},
    {"Cb1": 0.8},
    {"k1": 1.055, "k2": 0.908, "Cb1": 0.816, "Cb2": 0.807, "w2": 1.125},
    {"k1": 1.165, "k2": 1.043, "Cb1": 1.092, "Cb2": 1.017, "w2": 1.174},
    {"k1": 1.1, "Cb1": 0.95, "w2": 0.9},
)
#: ``nnmpc-input-<T>``: the ``'input-kalman'`` estimate with ``input_disturbance_time`` T s.
CONTROLLERS = ("pi", "pi-noguard", "lmpc", "lmpc-noguard", "lmpc-ungated", "nmpc",
               "nmpc-noguard", "nmpc-ungated", "nnmpc", "nnmpc-input", "nnmpc-input-10",
               "nnmpc-input-30", "nnmpc-parallel",
               "nnmpc-none")
NOISY_BASES = ("disturbance", "steps")
NOISY_SEEDS = (0, 1, 2)


def ungated(controller):
    """The controller with its peak guard always engaged (no PeakEvidence gate)."""
    controller._evidence = None
    return controller


def factories(names, model, guard=True):
    g = {} if guard else {"peak_margin": None}
    off = {"peak_margin": None}
    make = {
        "pi": lambda: PIController.simc(peak_guard=guard),
        "pi-noguard": lambda: PIController.simc(peak_guard=False),
        "lmpc": lambda: LinearMPC(config=LinearMPCConfig(**g)),
        "lmpc-noguard": lambda: LinearMPC(config=LinearMPCConfig(**off)),
        "lmpc-ungated": lambda: ungated(LinearMPC()),
        "nmpc": lambda: IdealNMPC(config=NMPCConfig(**g)),
        "nmpc-noguard": lambda: IdealNMPC(config=NMPCConfig(**off)),
        "nmpc-ungated": lambda: ungated(IdealNMPC()),
        "nnmpc": lambda: NNMPC(model, NNMPCConfig(**g)),
        "nnmpc-input": lambda: NNMPC(model, NNMPCConfig(bias_correction="input-kalman",
                                                        **g)),
        "nnmpc-input-10": lambda: NNMPC(model, NNMPCConfig(
            bias_correction="input-kalman", input_disturbance_time=10.0, **g)),
        "nnmpc-input-30": lambda: NNMPC(model, NNMPCConfig(
            bias_correction="input-kalman", input_disturbance_time=30.0, **g)),
        "nnmpc-parallel": lambda: NNMPC(model, NNMPCConfig(bias_correction="parallel",
                                                           **g)),
        "nnmpc-none": lambda: NNMPC(model, NNMPCConfig(bias_correction="none", **g)),
    }
    return {name: make[name] for name in names}


def run(plant, controller, sc):
    """The closed loop and the steps its peak guard limited or capped (the warning
    silenced)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ReachabilityWarning)
        res = run_closed_loop(plant, controller, sc)
    limited = getattr(controller, "n_setpoint_limited", None)
    return res, getattr(controller, "n_input_capped", 0) if limited is None else limited


def noisy_table(plant, makers):
    """Mean IAE / TV(u) over the seeds per noisy scenario, and the ratios to the LMPC."""
    print(f"\n{'scenario':<12} {'noise':>5} {'controller':<14} {'IAE':>8} {'TV(u)':>8} "
          f"{'fail':>4} {'IAE/lmpc':>8} {'TV/lmpc':>8}")
    for base in NOISY_BASES:
        for sigma in NOISE_LEVELS:
            scs = noise_scenarios(base, levels=(sigma,), seeds=NOISY_SEEDS)
            rows = {}
            for name, make in makers.items():
                ms = [run(plant, make(), sc)[0].metrics() for sc in scs]
                rows[name] = (np.mean([m.iae for m in ms]), np.mean([m.tv_u for m in ms]),
                              sum(m.n_failed for m in ms))
            ref = rows.get("lmpc")
            for name, (iae, tv, fail) in rows.items():
                ratio = (f"{iae / ref[0]:>8.3f} {tv / ref[1]:>8.3f}" if ref
                         else f"{'-':>8} {'-':>8}")
                print(f"{base:<12} {sigma:>5g} {name:<14} {iae:>8.3f} {tv:>8.2f} "
                      f"{fail:>4d} {ratio}", flush=True)


def fmt(value, width, digits):
    if isinstance(value, float) and math.isinf(value):
        return f"{'inf':>{width}}"
    if isinstance(value, float) and math.isnan(value):
        return f"{'-':>{width}}"
    return f"{value:>{width}.{digits}f}"


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controllers", nargs="+", choices=CONTROLLERS,
                        default=["pi", "lmpc", "lmpc-noguard", "lmpc-ungated", "nmpc",
                                 "nnmpc", "nnmpc-parallel"])
    parser.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.01, 0.05],
                        help="measurement-noise standard deviations (mol/l)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the noise")
    parser.add_argument("--hold", type=float, default=MISMATCH_HOLD,
                        help="hold of each setpoint (s)")
    parser.add_argument("--n-mismatches", type=int, default=len(MISMATCHES),
                        help="use the first N mismatches of the family")
    parser.add_argument("--model", type=Path, default=None,
                        help="a saved control model (.npz); default: the control model, "
                             "fitted once and cached (benchmarks/_control_model.py)")
    parser.add_argument("--no-guard", action="store_true",
                        help="no peak guard in any controller (peak_margin=None, "
                             "peak_guard=False: the controllers before the peak guard)")
    parser.add_argument("--skip-mismatch", action="store_true",
                        help="only the noisy nominal scenarios")
    parser.add_argument("--skip-noisy", action="store_true",
                        help="only the mismatch table")
    args = parser.parse_args(argv)

    plant = CSTR()
    model = None
    if any(name.startswith("nnmpc") for name in args.controllers):
        model = cached_control_model(args.model)
    makers = factories(args.controllers, model, guard=not args.no_guard)
    print(f"# cstrctl {__version__}, Python {platform.python_version()}, numpy "
          f"{np.__version__}, {platform.machine()}; hold {args.hold:g} s, noise seed "
          f"{args.seed}; peak guard {'off' if args.no_guard else 'on'}")
    header = (f"{'mismatch':<44} {'noise':>5} {'controller':<14} {'IAE':>8} {'IAE_R':>7} "
              f"{'TV(u)':>7} "
              f"{'offR':>6} {'pin':>3} {'settleR':>7} {'unr':>3} {'fail':>4} {'ms':>6} "
              f"{'h_max':>5} {'lim':>5}")
    print(header)
    print("-" * len(header))
    for mismatch in [] if args.skip_mismatch else MISMATCHES[:args.n_mismatches]:
        for sigma in args.noise:
            sc = mismatch_scenario(mismatch, hold=args.hold, noise_std=sigma,
                                   seed=args.seed)
            for name, make in makers.items():
                res, n_limited = run(plant, make(), sc)
                m = res.metrics()
                print(f"{mismatch_label(mismatch):<44} {sigma:>5g} {name:<14} "
                      f"{fmt(m.iae, 8, 2)} {fmt(m.iae_reachable, 7, 2)} {fmt(m.tv_u, 7, 2)} "
                      f"{fmt(m.max_abs_offset_reachable, 6, 3)} "
                      f"{m.n_saturated_reachable:>3d} "
                      f"{fmt(m.max_settling_time_reachable, 7, 1)} {m.n_unreachable:>3d} "
                      f"{m.n_failed:>4d} {fmt(m.solve_ms_median, 6, 3)} "
                      f"{fmt(float(res.h.max()), 5, 0)} {n_limited:>5d}", flush=True)
    print("# IAE_R: IAE at reachable setpoints (at an unreachable one the error is the "
          "plant's: riding a transient above the peak, the level climbing, scores better "
          "there than holding the peak); offR: worst |r - Cb| at the end of a segment at "
          "a reachable setpoint (not a saturated transient); pin: reachable segments "
          "ending with w1 on a bound; "
          "settleR: largest settling time at reachable setpoints (inf: one never "
          "settles); unr: unreachable setpoints (flagged, not scored); h_max: highest "
          "level (the peak's level is about 59 nominally; 420 at w1 = 4); lim: steps whose "
          "setpoint the peak guard limited (PI: whose input it capped)")
    if not args.skip_noisy:
        noisy_table(plant, makers)


if __name__ == "__main__":
    main()
