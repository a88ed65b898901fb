"""Tests of the sweep spec and its design (cstrctl.sweep.spec, cstrctl.sweep.design):
every bad key and value is an error naming it, before any work; the design's cases."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cstrctl import cli
from cstrctl._constants import CONTROLLERS, MISMATCH_PARAMETERS, SCENARIOS
from cstrctl.scenarios import scenario
from cstrctl.sweep import SweepSpec, design, load_spec, mismatch_label, model_key
from cstrctl.workflow import ConfigError, RunConfig

SHORT = {"scenarios": {"duration": 10.0}}


def spec_of(grid=None, lhs=None, base=None, head=None):
    mapping = {"base": SHORT if base is None else base, "grid": grid or {}}
    if lhs is not None:
        mapping["lhs"] = lhs
    if head is not None:
        mapping["sweep"] = head
    return SweepSpec.from_dict(mapping)


# ------------------------------------------------------------------ bad specs
BAD_SPECS = [
    ({"study": {}}, r"unknown table `study`"),
    ({"sweep": {"title": "x"}}, r"unknown key `sweep.title`"),
    ({"sweep": {"name": ""}}, r"`sweep.name` must be a non-empty string"),
    ({"sweep": {"base": 3}}, r"`sweep.base` must be a path"),
    ({"sweep": {"base": "no/such/file.toml"}}, r"`sweep.base`: no such run configuration"),
    ({"grid": []}, r"`grid` must be a table"),
    ({"grid": {"controllers": ["pi"]}}, r"unknown axis `controllers`"),
    ({"grid": {"controller": ["pid"]}}, r"`grid.controller` must be one of"),
    ({"grid": {"controller": "pi"}}, r"`grid.controller` must be a non-empty list"),
    ({"grid": {"controller": []}}, r"`grid.controller` must be a non-empty list"),
    ({"grid": {"controller": ["pi", "pi"]}}, r"`grid.controller` must be a list without "
                                             r"repetitions"),
    ({"grid": {"scenario": ["step"]}}, r"`grid.scenario` must be one of"),
    ({"grid": {"seed": [-1]}}, r"`grid.seed` must be an integer >= 0"),
    ({"grid": {"seed": [1.5]}}, r"`grid.seed` must be an integer >= 0"),
    ({"grid": {"noise_std": [-0.1]}}, r"`grid.noise_std` must be a finite number >= 0"),
    ({"grid": {"noise_std": [math.inf]}}, r"`grid.noise_std` must be a finite number"),
    ({"grid": {"mismatch": [{"k3": 1.1}]}}, r"unknown mismatch parameter `grid.mismatch.k3`"),
    ({"grid": {"mismatch": [{"k1": 0.0}]}}, r"`grid.mismatch.k1` must be a finite factor > 0"),
    ({"grid": {"mismatch": [1.1]}}, r"`grid.mismatch` must be a table of factors"),
    ({"grid": {"mismatch": {"k1": [-1.0]}}}, r"`grid.mismatch.k1` must be a finite factor"),
    ({"grid": {"mismatch": {"k9": [1.0]}}}, r"unknown axis `mismatch.k9`"),
    ({"grid": {"mpc": {"N3": [1]}}}, r"unknown axis `mpc.N3`; known keys of \[mpc\]"),
    ({"grid": {"mpc": {"dt": [0.1]}}}, r"`mpc.dt` cannot be an axis: the run takes it from "
                                       r"`data.dt`"),
    ({"grid": {"plant": {"k1": [1.0]}}}, r"unknown axis `plant.k1`"),
    ({"grid": {"models": {"controls": {"alpha": [1.0]}}}}, r"\[models\] has no table "
                                                           r"`controls`"),
    ({"lhs": {"seed": 0, "noise_std": [0, 0.1]}}, r"`lhs.n` must be an integer"),
    ({"lhs": {"n": 0, "noise_std": [0, 0.1]}}, r"`lhs.n` must be an integer >= 1"),
    ({"lhs": {"n": 10**9, "noise_std": [0, 0.1]}}, r"`lhs.n` must be an integer 1 <= n"),
    ({"lhs": {"n": 5}}, r"\[lhs\] needs at least one range"),
    ({"lhs": {"n": 5, "noise_std": [0.1, 0.0]}}, r"`lhs.noise_std` must be a range \[low, "
                                                  r"high\] with low < high"),
    ({"lhs": {"n": 5, "noise_std": [0.1]}}, r"`lhs.noise_std` must be a range"),
    ({"lhs": {"n": 5, "noise_std": [-1.0, 0.1]}}, r"`lhs.noise_std` must be a finite number"),
    ({"lhs": {"n": 5, "mismatch": {"k1": [0.0, 1.2]}}}, r"`lhs.mismatch.k1` must be a "
                                                         r"finite factor > 0"),
    ({"lhs": {"n": 5, "mpc": {"N2": [5, 10]}}}, r"`lhs.mpc.N2` is not a continuous setting"),
    ({"lhs": {"n": 5, "seed": 0, "controller": [0, 1]}}, r"`lhs.controller` cannot be drawn"),
    ({"grid": {"noise_std": [0.0]}, "lhs": {"n": 2, "noise_std": [0.0, 0.1]}},
     r"axis `noise_std` is in both \[grid\] and \[lhs\]"),
    ({"grid": {"mismatch": [{"k1": 1.1}]}, "lhs": {"n": 2, "mismatch": {"k2": [0.9, 1.1]}}},
     r"`mismatch` \(a family of plants\) and `mismatch.<p>` axes cannot be combined"),
    ({"base": {"mpc": {"N9": 1}}}, r"\[base\] unknown configuration key `mpc.N9`"),
    ({"base": {"scenarios": {"duration": -1.0}}}, r"\[base\] `scenarios.duration` must be"),
]


@pytest.mark.parametrize(("mapping", "match"), BAD_SPECS)
def test_bad_spec_is_an_error_naming_the_key(mapping, match):
    with pytest.raises(ConfigError, match=match):
        SweepSpec.from_dict(mapping)


BAD_DESIGNS = [
    ({"mpc": {"N2": [0, 7]}}, r"the case with mpc.N2 = 0: `mpc.N2` must be an integer >= 1"),
    ({"mpc": {"N2": [1]}}, r"the case with mpc.N2 = 1: `mpc.Nu` must be <= `mpc.N2`"),
    ({"nnmpc": {"method": ["newton"]}, "controller": ["nnmpc"]},
     r"`nnmpc.method` must be one of"),
    ({"pi": {"tau_c": ["fast"]}, "controller": ["pi"]}, r"`pi.tau_c` must be a number"),
    ({"mismatch": [{"Cb2": 300.0}]}, r"the simulated plant of the mismatch \(Cb2 x300\) is "
                                     r"not a valid plant: `mismatch.Cb2` must be smaller"),
]


@pytest.mark.parametrize(("grid", "match"), BAD_DESIGNS)
def test_bad_values_of_the_cases_are_errors_before_any_work(grid, match):
    spec = spec_of(grid)
    with pytest.raises(ConfigError, match=match):
        design(spec)


def test_too_many_cases_is_refused_before_they_are_built():
    grid = {"seed": list(range(1000)), "noise_std": [0.001 * i for i in range(1000)]}
    with pytest.raises(ConfigError, match=r"the design has 25000000 cases"):
        design(spec_of(grid))


def test_spec_file_errors_name_the_file_and_the_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[grid]\ncontroler = ['pi']\n")
    with pytest.raises(ConfigError, match=r"bad.toml: unknown axis `controler`"):
        load_spec(path)
    path.write_text("[grid\n")
    with pytest.raises(ConfigError, match=r"bad.toml: not valid TOML"):
        load_spec(path)
    with pytest.raises(FileNotFoundError):
        load_spec(tmp_path / "missing.toml")


def test_cli_reports_a_bad_spec_in_one_line_and_does_no_work(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text("[grid]\n'mpc.N2' = [0]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "cstrctl sweep: error:" in err and "`mpc.N2` must be an integer >= 1" in err
    assert not out.exists()


def test_cli_engines_are_exclusive():
    done = subprocess.run([sys.executable, "-m", "cstrctl.cli", "sweep", "x.toml", "--out",
                           "o", "--workers", "2", "--dask-local", "2"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and "not allowed with argument" in done.stderr


# ------------------------------------------------------------------ the design
def test_base_file_and_inline_tables_compose(tmp_path):
    (tmp_path / "run.toml").write_text("[mpc]\nN2 = 9\n[scenarios]\nduration = 20.0\n")
    (tmp_path / "spec.toml").write_text('[sweep]\nname = "s"\nbase = "run.toml"\n'
                                        "[base.mpc]\nrho = 0.2\n")
    spec = load_spec(tmp_path / "spec.toml")
    assert (spec.base.lmpc.N2, spec.base.lmpc.rho, spec.base.scenarios.duration) == \
        (9, 0.2, 20.0)
    assert spec.base == RunConfig.from_dict({"mpc": {"N2": 9, "rho": 0.2},
                                             "scenarios": {"duration": 20.0}})


@pytest.mark.parametrize("grid", [
    {"controller": ["pi", "lmpc"], "seed": [0, 1, 2]},
    {"controller": ["open-loop"], "scenario": ["steps", "disturbance"], "noise_std": [0, 0.01]},
    {"controller": ["pi"], "mismatch": [{}, {"k1": 1.1}, {"k2": 0.9, "w2": 1.2}]},
])
def test_the_grid_is_crossed_in_full_first_axis_slowest(grid):
    d = design(spec_of(grid))
    sizes = [len(v) for v in grid.values()]
    implicit = [a for a in ("controller", "scenario", "seed") if a not in grid]
    n_implicit = {"controller": len(CONTROLLERS), "scenario": len(SCENARIOS), "seed": 1}
    assert d.n_cases == math.prod(sizes) * math.prod(n_implicit[a] for a in implicit)
    assert [c["case"] for c in d.cases] == list(range(d.n_cases))
    assert len({c["case_id"] for c in d.cases}) == d.n_cases
    last = list(grid)[-1]
    column = last if last != "mismatch" else "mismatch"
    first_block = [c[column] for c in d.cases[:len(grid[last])]]
    assert len(set(first_block)) == len(grid[last])  # the last axis varies fastest


def test_defaults_every_controller_the_bases_scenarios_and_seed():
    d = design(spec_of(base={"scenarios": {"duration": 10.0, "names": ["steps", "near-peak"],
                                           "seed": 4}}))
    assert {c["controller"] for c in d.cases} == set(CONTROLLERS)
    assert {c["scenario"] for c in d.cases} == {"steps", "near-peak"}
    assert {c["seed"] for c in d.cases} == {4}


@pytest.mark.parametrize("name", SCENARIOS)
def test_noise_defaults_to_each_scenarios_own(name):
    d = design(spec_of({"controller": ["pi"], "scenario": [name]}))
    assert d.cases[0]["noise_std"] == scenario(name).noise_std


def test_settings_a_controller_ignores_are_empty_and_its_cases_kept_once():
    grid = {"controller": ["pi", "lmpc", "nmpc"], "scenario": ["steps"], "mpc": {"N2": [7, 10]},
            "lmpc": {"rho": [0.05, 0.5]}, "pi": {"tau_c": [1.0, 2.0]}}
    d = design(spec_of(grid))
    by = {name: [c for c in d.cases if c["controller"] == name] for name in grid["controller"]}
    assert len(by["pi"]) == 2 and {c["mpc.N2"] for c in by["pi"]} == {None}
    assert {c["pi.tau_c"] for c in by["pi"]} == {1.0, 2.0}
    assert len(by["lmpc"]) == 4 and {c["pi.tau_c"] for c in by["lmpc"]} == {None}
    assert len(by["nmpc"]) == 2 and {c["lmpc.rho"] for c in by["nmpc"]} == {None}
    config = d.config_of(by["lmpc"][-1]["case"])
    assert (config.lmpc.N2, config.lmpc.rho, config.nmpc.N2) == (10, 0.5, 10)


@pytest.mark.parametrize(("n", "seed"), [(7, 0), (20, 1), (50, 12)])
def test_latin_hypercube_is_seeded_and_stratified(n, seed):
    lhs = {"n": n, "seed": seed, "noise_std": [0.0, 0.05], "mismatch": {"k1": [0.8, 1.2]},
           "mpc": {"rho": [0.01, 0.1]}}
    d = design(spec_of({"controller": ["lmpc"], "scenario": ["steps"]}, lhs))
    assert d.n_cases == n
    for axis, (lo, hi) in (("noise_std", (0.0, 0.05)), ("mismatch.k1", (0.8, 1.2)),
                           ("mpc.rho", (0.01, 0.1))):
        values = np.array([c[axis] for c in d.cases])
        assert np.all((values >= lo) & (values <= hi))
        strata = np.floor((values - lo) / (hi - lo) * n).astype(int)
        assert sorted(strata) == list(range(n))  # one point in each of the n strata
    again = design(spec_of({"controller": ["lmpc"], "scenario": ["steps"]}, lhs))
    assert again.cases == d.cases
    other = design(spec_of({"controller": ["lmpc"], "scenario": ["steps"]},
                           {**lhs, "seed": seed + 1}))
    assert [c["noise_std"] for c in other.cases] != [c["noise_std"] for c in d.cases]


def test_mismatch_factors_are_resolved_and_labelled():
    d = design(spec_of({"controller": ["pi"], "scenario": ["steps"],
                        "mismatch": {"Cb1": [0.9, 1.0]}}))
    assert [c["mismatch.Cb1"] for c in d.cases] == [0.9, 1.0]
    assert all(c[f"mismatch.{p}"] == 1.0 for c in d.cases for p in MISMATCH_PARAMETERS
               if p != "Cb1")
    assert [c["mismatch"] for c in d.cases] == ["Cb1 x0.9", "nominal"]
    assert mismatch_label({"k1": 1.1, "w2": 0.8, "k2": 1.0}) == "k1 x1.1, w2 x0.8"


def test_model_key_follows_what_determines_the_model():
    base = RunConfig.from_dict(SHORT)
    key = model_key(base)
    assert key == model_key(RunConfig.from_dict(SHORT))
    for same in ({"mpc": {"N2": 10}}, {"nnmpc": {"bias_correction": "parallel"}},
                 {"scenarios": {"seed": 3}}, {"test_data": {"seed": 5}}):
        assert model_key(base.replace(**same)) == key, same
    for other in ({"models": {"control": {"hidden_layer_size": 5}}},
                  {"control_data": {"n_samples": 40_000}}, {"data": {"seed": 1}},
                  {"plant": {"k1": 1.1}}, {"models": {"nnmpc": "paper"}},
                  # the control model's fits and the region its steady states are checked on
                  {"models": {"control_fits": 1}},
                  {"scenarios": {"names": ["near-peak"], "mismatch": []}}):
        assert model_key(base.replace(**other)) != key, other
    # the paper network is fitted once, whatever control_fits
    paper = base.replace(models={"nnmpc": "paper"})
    assert model_key(paper.replace(models={"control_fits": 1})) == model_key(paper)


def test_nnmpc_cases_share_a_model_per_identification_setting():
    grid = {"controller": ["nnmpc", "pi"], "nnmpc": {"bias_correction": ["none", "one-step"]},
            "models": {"control": {"hidden_layer_size": [5, 7]}}}
    d = design(spec_of(grid))
    nn = [c for c in d.cases if c["controller"] == "nnmpc"]
    assert len(nn) == 4 * len(SCENARIOS) and len(d.models) == 2
    assert {c["model"] for c in nn} == set(d.models)
    for key in d.models:
        first = next(c["case"] for c in nn if c["model"] == key)
        fit_config = RunConfig.from_dict(json.loads(d.model_config_json(key)))
        assert model_key(d.config_of(first)) == key == model_key(fit_config)
    assert all(c["model"] is None for c in d.cases if c["controller"] == "pi")


def test_digest_changes_with_the_spec():
    a = spec_of({"controller": ["pi"]})
    assert a.digest() == spec_of({"controller": ["pi"]}).digest()
    assert a.digest() != spec_of({"controller": ["pi", "lmpc"]}).digest()
    assert a.digest() != spec_of({"controller": ["pi"]},
                                 base={"scenarios": {"duration": 12.0}}).digest()
