"""Throughput of ``cstrctl sweep``: cases per second on 1 and 2 loky workers and a 2-worker
Dask LocalCluster, the parallel efficiency, and the per-task overhead of each engine.

Three workloads, each timed on every engine after a warm-up (worker processes started,
cstrctl imported; only the case phase is timed):

- the robustness preset's mix (``sweeps/robustness.toml``): every controller of
  ``cstrctl run`` on ``steps`` (600 samples) over 4 simulated plants x 2 noise levels x
  ``--seeds`` seeds (5: 200 cases); the NNMPC's model is fitted once, before the timing,
  and every engine reads it from the sweep's model cache;
- the cheapest 600-sample loops (the PI controller and the open loop x 5 noise levels x
  ``--seeds`` x 4 seeds), where the engines' overhead shows;
- the same with 2-sample loops: the overhead alone.

The overhead per task is ``(wall time x workers - sum of the tasks' own time) / cases``.
The load of the machine (``os.getloadavg``) is printed: on a shared machine the
efficiency is low.

Run from the repository root::

    python benchmarks/bench_sweep.py                 # 200 cases per workload
    python benchmarks/bench_sweep.py --seeds 10      # 400
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import tempfile

from cstrctl import __version__
from cstrctl.sweep import DaskEngine, LokyEngine, SweepSpec, design, run
from cstrctl.workflow import read_toml

#: The robustness preset, whose base, controllers, scenario and noise levels the mix takes.
PRESET = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                      "sweeps", "robustness.toml")
#: The preset's simulated plants the mix keeps: the nominal one and three single factors.
MISMATCH = [{}, {"k1": 1.1}, {"Cb1": 0.9}, {"w2": 1.1}]


def preset_mix(n_seeds, controllers=None):
    """The robustness preset's cases on 4 of its plants and `n_seeds` seeds (5
    controllers x 4 plants x 2 noise levels x seeds); `controllers` to keep fewer."""
    preset = read_toml(PRESET)
    grid = dict(preset["grid"])
    missing = [m for m in MISMATCH if m not in grid["mismatch"]]
    if missing:
        raise SystemExit(f"{PRESET} no longer has the plants {missing}: update MISMATCH.")
    grid.update(seed=list(range(n_seeds)), mismatch=MISMATCH)
    if controllers is not None:
        grid["controller"] = list(controllers)
    return SweepSpec.from_dict({"sweep": {"name": "throughput: the robustness mix"},
                                "base": preset["base"], "grid": grid})


def cheap(n_seeds, duration):
    """PI and open loop x 5 noise levels x seeds, each loop `duration` s long."""
    return SweepSpec.from_dict({
        "sweep": {"name": "throughput"},
        "base": {"scenarios": {"duration": duration}},
        "grid": {"controller": ["pi", "open-loop"], "scenario": ["steps"],
                 "seed": list(range(n_seeds)),
                 "noise_std": [0.0, 0.005, 0.01, 0.02, 0.05]}})


def measure(engine, sweep, warm, folder, models):
    """Cases/s of the timed sweep and the engine's overhead per task (s)."""
    for sub in ("warm", "timed"):  # the model cache: no fit inside the timing
        shutil.copytree(models, os.path.join(folder, sub, "models"))
    with engine:
        run(warm, os.path.join(folder, "warm"), engine=engine, report=False,
            progress=False)
        result = run(sweep, os.path.join(folder, "timed"), engine=engine, report=False,
                     progress=False)
    shutil.rmtree(folder, ignore_errors=True)
    seconds = result.timings["cases"]
    task = float(result.table["wall_s"].sum())
    workers = engine.n_workers
    overhead = (seconds * workers - task) / result.n_run
    return result.n_run, seconds, result.cases_per_second, task / result.n_run, overhead


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5,
                        help="seeds (40 cases each per workload)")
    args = parser.parse_args(argv)
    load = os.getloadavg()
    print(f"cstrctl {__version__}, Python {platform.python_version()}, {os.cpu_count()} "
          f"cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} (1, 5, 15 min)")
    engines = {"loky, 1 worker": lambda: LokyEngine(1),
               "loky, 2 workers": lambda: LokyEngine(2),
               "Dask LocalCluster, 2 workers": lambda: DaskEngine(n_workers=2)}
    cache = tempfile.mkdtemp(prefix="cstrctl-bench-sweep-models-")
    print("fitting the NNMPC's model once (the sweep's model cache) ...", flush=True)
    fit = run(preset_mix(1, ["nnmpc"]), cache, engine=LokyEngine(1), report=False, progress=False,
              limit=1)
    models = os.path.join(cache, "models")
    print(f"fitted in {fit.timings['models']:.1f} s")
    workloads = (("the robustness mix (5 controllers, 600-sample loops)",
                  preset_mix(args.seeds), preset_mix(1)),
                 ("PI and open loop, 600-sample loops", cheap(4 * args.seeds, 120.0),
                  cheap(2, 120.0)),
                 ("2-sample closed loops (overhead)", cheap(4 * args.seeds, 0.4),
                  cheap(2, 0.4)))
    for label, sweep, warm in workloads:
        print(f"\n{label}: {design(sweep).n_cases} cases", flush=True)
        print(f"{'engine':<30} {'cases':>6} {'s':>7} {'cases/s':>8} {'eff.':>5} "
              f"{'task ms':>8} {'overhead ms/task':>17}")
        rates = {}
        for name, make in engines.items():
            folder = tempfile.mkdtemp(prefix="cstrctl-bench-sweep-")
            engine = make()
            n, seconds, rate, task, overhead = measure(engine, sweep, warm, folder, models)
            rates[name] = rate
            eff = rate / (rates["loky, 1 worker"] * engine.n_workers)
            print(f"{name:<30} {n:>6} {seconds:>7.2f} {rate:>8.2f} {eff:>5.2f} "
                  f"{1e3 * task:>8.2f} {1e3 * overhead:>17.2f}", flush=True)
    shutil.rmtree(cache, ignore_errors=True)
    load = os.getloadavg()
    print(f"\nload average after: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; efficiency = "
          f"cases/s / (workers x cases/s of 1 loky worker)")


if __name__ == "__main__":
    main()
