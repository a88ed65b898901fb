"""Where the time of a closed-loop run goes: the plant integration against the controller.

Runs the PI controller and the open loop on the ``steps`` scenario (600 samples) and, in the
same process, the same 600 one-sample ``CSTR.step`` integrations alone. Prints medians over
the repeats, the runner's overhead beyond them, and the share of the plant in a run.

Run from the repository root::

    python benchmarks/bench_simulation.py            # 5 repeats
    python benchmarks/bench_simulation.py --repeats 9
"""

from __future__ import annotations

import argparse
import platform

import numpy as np
from _timing import median_time

from cstrctl import __version__
from cstrctl.controllers import OpenLoop, PIController
from cstrctl.plant import CSTR
from cstrctl.simulation import run_closed_loop, scenario


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    plant = CSTR()
    sc = scenario("steps")
    print(f"cstrctl {__version__}, Python {platform.python_version()}, "
          f"{platform.machine()}; steps scenario, {sc.n_samples} samples, "
          f"median of {args.repeats}")

    t_pi, _, res = median_time(lambda: run_closed_loop(plant, PIController.simc(), sc),
                            args.repeats)
    u = res.u

    def plant_only():
        x = np.array(sc.x0)
        for uk in u:
            x = plant.step(x, uk, sc.dt)
        return x

    t_plant, _, _ = median_time(plant_only, args.repeats)
    t_open, _, _ = median_time(lambda: run_closed_loop(plant, OpenLoop(), sc), args.repeats)
    n = sc.n_samples
    controller_ms = float(np.median(res.solve_time)) * 1e3
    print(f"closed loop, PI           {t_pi:8.3f} s   {1e3 * t_pi / n:7.3f} ms per sample")
    print(f"closed loop, open loop    {t_open:8.3f} s   {1e3 * t_open / n:7.3f} ms per sample")
    print(f"plant alone (CSTR.step)   {t_plant:8.3f} s   {1e3 * t_plant / n:7.3f} ms per sample")
    print(f"PI controller step        {'':8s}     {controller_ms:7.3f} ms per sample (median)")
    print(f"plant share of a PI run   {t_plant / t_pi:8.1%}")
    print(f"runner overhead per sample {1e3 * (t_pi - t_plant) / n:6.3f} ms "
          "(controller + bookkeeping)")


if __name__ == "__main__":
    main()
