"""How long identification data takes to generate.

Times ``generate_identification_data`` for 8000 samples (MATLAB's training record) and
100 000 samples, and, in the same process, two baselines that simulate the same 8000
samples one solver call per sample with the state carried over (MATLAB's loop): with
``CSTR.step`` (the package's own integrator, so the ratio is what integrating whole
constant-input stretches buys) and with a naive ``solve_ivp`` DOP853 call per sample on
``CSTR.rhs`` (what a straightforward implementation does). Prints medians over the
repeats and the speed-ups.

Run from the repository root::

    python benchmarks/bench_data.py            # 5 repeats
    python benchmarks/bench_data.py --repeats 9
"""

from __future__ import annotations

import argparse
import dataclasses
import platform

import numpy as np
from _timing import median_time
from scipy.integrate import solve_ivp

from cstrctl import __version__
from cstrctl.data import IdentificationConfig, generate_identification_data
from cstrctl.plant import CSTR


def step_per_sample(plant, x0, u, dt):
    """One CSTR.step call per sample with the state carried over (same integrator)."""
    x = np.empty((u.size, 2))
    x[0] = x0
    for k in range(u.size - 1):
        x[k + 1] = plant.step(x[k], u[k], dt)
    return x


def naive_per_sample(plant, x0, u, dt, rtol=1e-11, atol=1e-13):
    """One solve_ivp (DOP853) call per sample with the state carried over."""
    x = np.empty((u.size, 2))
    x[0] = x0
    for k in range(u.size - 1):
        sol = solve_ivp(lambda t, s, w=u[k]: plant.rhs(t, s, w), (0.0, dt), x[k],
                        method="DOP853", rtol=rtol, atol=atol)
        x[k + 1] = sol.y[:, -1]
    return x


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="repeats per timing (5)")
    args = parser.parse_args(argv)
    repeats = max(args.repeats, 1)

    print(f"cstrctl {__version__}, numpy {np.__version__}, Python {platform.python_version()}"
          f", {platform.machine()}; median (min) of {repeats} repeats")
    matlab = IdentificationConfig()  # MATLAB's training record: 8000 samples, seed 0
    n_matlab = matlab.n_samples
    rows = {}
    for n in (n_matlab, 100_000):
        config = dataclasses.replace(matlab, n_samples=n)
        med, best, ds = median_time(lambda c=config: generate_identification_data(c), repeats)
        rows[n] = (med, ds)
        print(f"generate_identification_data, {n:>7} samples: {med:8.3f} s ({best:.3f} s), "
              f"{1e6 * med / n:6.1f} us/sample")

    for limits in ((20.0, 23.0), (21.0, 22.0)):
        config = dataclasses.replace(matlab, output_limits=limits)
        med, best, ds = median_time(lambda c=config: generate_identification_data(c), repeats)
        print(f"  with output limits {limits}, {n_matlab:>5} samples: {med:8.3f} s "
              f"({best:.3f} s), {len(ds.segment_starts)} segments")

    fast_time, fast = rows[n_matlab]
    plant = CSTR()
    for label, baseline in (("CSTR.step per sample", step_per_sample),
                            ("solve_ivp DOP853 per sample", naive_per_sample)):
        base_time, base_best, x_base = median_time(
            lambda b=baseline: b(plant, fast.x[0], fast.u[:, 0], fast.dt), repeats)
        print(f"baseline, {label:>27}, {n_matlab} samples: {base_time:8.3f} s "
              f"({base_best:.3f} s); speed-up {base_time / fast_time:5.1f}x; "
              f"max |x - x_baseline| {np.abs(fast.x - x_base).max():.1e}")


if __name__ == "__main__":
    main()
