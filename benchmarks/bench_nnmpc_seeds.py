"""How much the NNMPC's closed loop depends on the seed of its control model.

Fits :func:`cstrctl.narx.fit_control_model` with several ``random_state`` values and runs
the NNMPC (default settings) and, once, the ideal NMPC on ``steps`` and ``matlab-demo``.
Prints IAE and TV(u) with their ratios to the ideal, the segment-end offsets and the median
step time.

Run from the repository root::

    python benchmarks/bench_nnmpc_seeds.py             # seeds 0 1 2
    python benchmarks/bench_nnmpc_seeds.py --seeds 0 3 4
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

from cstrctl import CSTR, narx
from cstrctl.controllers import NNMPC, IdealNMPC, NMPCConfig, NNMPCConfig
from cstrctl.simulation import run_closed_loop, scenario

#: The scenarios of issue 10's seed target.
SEED_SCENARIOS = ("steps", "matlab-demo")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    args = parser.parse_args(argv)
    plant = CSTR()
    scenarios = {name: scenario(name) for name in SEED_SCENARIOS}  # built once, every row
    ideal = {name: run_closed_loop(plant, IdealNMPC(plant, NMPCConfig()), sc).metrics()
             for name, sc in scenarios.items()}
    for name, m in ideal.items():
        print(f"ideal NMPC {name:>11}: IAE {m.iae:.3f}  TV(u) {m.tv_u:.2f}")
    for seed in args.seeds:
        start = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model = narx.fit_control_model(random_state=seed)
        fit_time = time.perf_counter() - start
        for name, sc in scenarios.items():
            m = run_closed_loop(plant, NNMPC(model, NNMPCConfig()), sc).metrics()
            offsets = np.round([abs(s.offset) for s in m.segments], 4)
            print(f"seed {seed} (fit {fit_time:.1f} s) {name:>11}: IAE {m.iae:.3f} "
                  f"({100 * (m.iae / ideal[name].iae - 1):+.2f} %)  TV(u) {m.tv_u:.2f} "
                  f"({100 * (m.tv_u / ideal[name].tv_u - 1):+.1f} %)  |offsets| {offsets}  "
                  f"median {m.solve_ms_median:.2f} ms/step")


if __name__ == "__main__":
    main()
