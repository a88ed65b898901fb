"""Keys renamed in error messages (cstrctl._validate.rename_keys): the one rule by which an
object's error names the key of the TOML file, the scenario table or the sweep spec."""

from __future__ import annotations

import pytest

from cstrctl._validate import rename_keys
from cstrctl.scenarios import Scenario
from cstrctl.sweep import SweepSpec
from cstrctl.workflow import ConfigError, RunConfig

RENAMES = [
    # (message, renames, expected)
    ("`N2` must be > 0.", {"N2": "mpc.N2"}, "`mpc.N2` must be > 0."),
    ("`Nu` must be <= `N2`; got Nu=3.", {"N2": "mpc.N2", "Nu": "mpc.Nu"},
     "`mpc.Nu` must be <= `mpc.N2`; got Nu=3."),
    ("`hold[1]` must be > 0.", {"hold": "custom[0].hold"}, "`custom[0].hold[1]` must be > 0."),
    ("`mismatch.k1` must be a factor.", {"mismatch": "grid.mismatch"},
     "`grid.mismatch.k1` must be a factor."),
    ("`bad_samples entry` must be >= 1.", {"bad_samples": "custom[2].bad_samples"},
     "`custom[2].bad_samples entry` must be >= 1."),
    # whole keys only: `n` is not the start of `n_samples`, nor a word outside backticks
    ("`n_samples` and n must be > 0.", {"n": "data.n"}, "`n_samples` and n must be > 0."),
    # the longest key first, every place once (no `a.a.b`)
    ("`n_samples`, `n`", {"n": "a.n", "n_samples": "a.n_samples"},
     "`a.n_samples`, `a.n`"),
    ("`k1` and `k1`", {"k1": "k1.k1"}, "`k1.k1` and `k1.k1`"),
    # a rename, not a prefix
    ("`hidden_layer_size` must be >= 1.", {"hidden_layer_size": "hidden_sizes"},
     "`hidden_sizes` must be >= 1."),
    # a key with a dot, as written in a spec's grid
    ("`mpc.N2` must be > 0.", {"mpc.N2": "grid.mpc.N2"}, "`grid.mpc.N2` must be > 0."),
    ("`mpc.N2x` is unknown.", {"mpc.N2": "grid.mpc.N2"}, "`mpc.N2x` is unknown."),
    ("no key named here.", {"N2": "mpc.N2"}, "no key named here."),
    ("`N2` must be > 0.", {}, "`N2` must be > 0."),
]


@pytest.mark.parametrize(("message", "renames", "expected"), RENAMES)
def test_rename_keys(message, renames, expected):
    assert rename_keys(message, renames) == expected


BAD_TABLES = [
    {"hold": [1.0, 2.0]},
    {"hold": -1.0},
    {"setpoints": [21.0, -1.0]},
    {"setpoints": [30.0]},
    {"plant_mismatch": {"k1": 9.0}},
    {"bad_samples": [0]},
    {"noise_std": -0.1},
    {"x0": 3},
]


@pytest.mark.parametrize("change", BAD_TABLES, ids=[str(t) for t in BAD_TABLES])
@pytest.mark.parametrize("index", [0, 1])
def test_a_run_names_a_scenario_tables_keys_as_the_table_does_in_full(change, index):
    good = {"name": "good", "setpoints": [21.0]}
    table = {"name": "bad", "setpoints": [21.0], **change}
    with pytest.raises((TypeError, ValueError)) as alone:
        Scenario.from_dict(table)
    with pytest.raises(ConfigError) as in_run:
        RunConfig.from_dict({"scenarios": {"custom": [good] * index + [table]}})
    keys = {key: f"scenarios.custom[{index}].{key}" for key in (*good, *table,
                                                                 "hold", "x0", "u_prev")}
    expected = rename_keys(str(alone.value), keys)
    assert expected != str(alone.value)  # the table's error names a key
    assert str(in_run.value) == expected


@pytest.mark.parametrize(("axis", "bad"), [("seed", -1), ("noise_std", -0.1),
                                           ("mismatch", {"k1": 0.0}),
                                           ("mismatch.k2", 0.0), ("controller", "pid")])
def test_a_spec_names_a_grid_or_range_key_in_full(axis, bad):
    grid = {"grid": {axis: [bad]}}
    with pytest.raises(ConfigError, match=rf"^`grid\.{axis}") as exc:
        SweepSpec.from_dict(grid)
    assert f"`{axis}" not in str(exc.value).replace(f"`grid.{axis}", "")
