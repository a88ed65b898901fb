"""Step time of the linear MPC: the QP handed to OSQP directly against the cvxpy path.

For each scenario runs the closed loop (``cstrctl.simulation.run_closed_loop``, exact
plant) with ``LinearMPCConfig(qp_interface=...)`` ``"osqp"`` and ``"cvxpy"``, alternated
in the same process, and prints per path the median time of the whole ``step()`` call
(filter, peak guard, QP, the parallel nominal plant of the guard), of the QP solve alone
and of the guard's parallel plant update, with IAE and the failed steps, then the ratio of
the medians (cvxpy / osqp). Issue 12 item 8: the target is a step of at most 0.3 ms.

Run from the repository root::

    python benchmarks/bench_lmpc.py
    python benchmarks/bench_lmpc.py --scenarios steps --repeats 5

Timings depend on the machine's load (other processes on the same cores stretch them).
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from cstrctl import CSTR, __version__
from cstrctl._constants import QP_INTERFACES
from cstrctl.controllers import LinearMPC, LinearMPCConfig
from cstrctl.simulation import run_closed_loop, scenario


def _timed(obj, name, times):
    """Replace ``obj.name`` by a wrapper appending the call's wall time to `times`."""
    method = getattr(obj, name)

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        out = method(*args, **kwargs)
        times.append(time.perf_counter() - start)
        return out

    setattr(obj, name, wrapper)


def run_once(qp_interface, sc):
    """One closed loop; the per-call times (s) of step, QP solve and parallel plant."""
    ctrl = LinearMPC(CSTR(), LinearMPCConfig(qp_interface=qp_interface))
    times = {"step": [], "qp": [], "plant": []}
    _timed(ctrl, "step", times["step"])
    _timed(ctrl._qp, "solve", times["qp"])
    _timed(ctrl._offset, "update", times["plant"])
    res = run_closed_loop(CSTR(), ctrl, sc)
    times["qp"] = times["qp"][-len(times["step"]):]       # without the warm-up solve
    return times, res


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["steps", "near-peak",
                                                           "disturbance"])
    parser.add_argument("--repeats", type=int, default=3,
                        help="closed loops per path and scenario, alternated")
    args = parser.parse_args(argv)
    print(f"cstrctl {__version__}, Python {platform.python_version()}, "
          f"{platform.machine()}")
    header = (f"{'scenario':<12} {'path':<6} {'step ms':>8} {'QP ms':>7} {'plant ms':>9} "
              f"{'IAE':>10} {'failed':>6}")
    print(header)
    for name in args.scenarios:
        sc = scenario(name)
        pooled = {qi: {"step": [], "qp": [], "plant": []} for qi in QP_INTERFACES}
        iae, failed = {}, {}
        for _ in range(args.repeats):
            for qi in QP_INTERFACES:
                times, res = run_once(qi, sc)
                for key, values in times.items():
                    pooled[qi][key] += values
                iae[qi], failed[qi] = res.metrics().iae, int((~res.success).sum())
        med = {qi: {k: 1e3 * float(np.median(v)) for k, v in pooled[qi].items()}
               for qi in QP_INTERFACES}
        for qi in QP_INTERFACES:
            m = med[qi]
            print(f"{name:<12} {qi:<6} {m['step']:8.3f} {m['qp']:7.3f} {m['plant']:9.3f} "
                  f"{iae[qi]:10.5f} {failed[qi]:6d}")
        fast, ref = med["osqp"], med["cvxpy"]
        print(f"{name:<12} ratio  {ref['step'] / fast['step']:8.1f} "
              f"{ref['qp'] / fast['qp']:7.1f}   (cvxpy / osqp; IAE rel. diff "
              f"{abs(iae['osqp'] / iae['cvxpy'] - 1):.1e})")


if __name__ == "__main__":
    main()
