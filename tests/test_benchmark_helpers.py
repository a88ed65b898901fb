"""The pieces the benchmark scripts share, against the package they measure: the reference
RK4 simulation of the validation benchmarks, and the sweep benchmark's robustness mix taken
from the preset file."""

from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pytest

from cstrctl.data import IdentificationConfig
from cstrctl.excitation import random_steps
from cstrctl.plant import CSTR

BENCHMARKS = pathlib.Path(__file__).resolve().parent.parent / "benchmarks"


def _script(name):
    """A benchmark module, loaded from its file (the scripts are not a package)."""
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_reference_records_start_at_rest_at_the_datas_sample_time():
    ref = _script("_cstr_reference")
    assert ref.DT == IdentificationConfig().dt
    assert np.abs(CSTR().rhs(0.0, ref.X0, 1.0)).max() < 1e-12
    assert np.array_equal(ref.X0, IdentificationConfig().initial_state())


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_reference_rk4_batch_is_the_plants_simulation(seed):
    ref = _script("_cstr_reference")
    rng = np.random.default_rng(seed)
    U = np.array([random_steps(300, ref.DT, hold_min=0.2, hold_max=4.0, rng=rng)
                  for _ in range(3)])
    X = ref.simulate_states(U)
    assert X.shape == (3, 300, 2)
    for u, x in zip(U, X, strict=True):
        exact = CSTR().simulate(ref.X0, u, ref.DT)[:-1]  # the state before each input
        assert np.abs(x - exact).max() < 1e-9  # the docstring's claim (measured 2e-10)


def test_the_sweep_benchmarks_mix_is_the_robustness_preset_on_fewer_plants():
    pytest.importorskip("pandas")
    from cstrctl.sweep import design, load_spec

    bench = _script("bench_sweep")
    preset = load_spec(bench.PRESET)
    mix = bench.preset_mix(2)
    axes, preset_axes = dict(mix.grid), dict(preset.grid)
    for axis in ("controller", "scenario", "noise_std"):
        assert axes[axis] == preset_axes[axis]
    assert axes["seed"] == (0, 1)
    assert set(axes["mismatch"]) < set(preset_axes["mismatch"])
    assert mix.base == preset.base
    assert design(mix).n_cases == 5 * 4 * 2 * 2
    assert dict(bench.preset_mix(1, ["pi"]).grid)["controller"] == ("pi",)
