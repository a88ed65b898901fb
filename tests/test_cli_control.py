"""Tests of the ``cstrctl control`` and ``cstrctl bench`` subcommands."""

import json

import pytest

from cstrctl.cli import main
from cstrctl.simulation import ClosedLoopResult


def test_control_prints_the_metrics(capsys, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    record, figure = tmp_path / "run.npz", tmp_path / "run.png"
    code = main(["control", "--scenario", "steps", "--controller", "pi", "--save",
                 str(record), "--plot", str(figure)])
    assert code == 0
    out = capsys.readouterr().out
    assert "scenario steps, controller PI (SIMC tau_c=2 s" in out
    assert "IAE 49.68" in out and "TV(u) 17.5" in out
    result = ClosedLoopResult.load(record)
    assert result.metrics().iae == pytest.approx(49.684, abs=1e-3)
    assert figure.stat().st_size > 0


def test_bench_writes_json(capsys, tmp_path):
    path = tmp_path / "bench.json"
    code = main(["bench", "--controllers", "pi", "open-loop", "--scenarios", "steps",
                 "--json", str(path)])
    assert code == 0
    out = capsys.readouterr().out
    assert "ms median" in out and "PI (SIMC, tau_c=2 s)" in out and "open loop" in out
    data = json.loads(path.read_text())
    pi = data["metrics"]["steps"]["PI (SIMC, tau_c=2 s)"]
    assert pi["iae"] == pytest.approx(49.684, abs=1e-3)
    assert pi["solve_ms_median"] > 0 and len(pi["segments"]) == 6
    assert data["metrics"]["steps"]["open loop"]["tv_u"] == 0.0
    assert "versions" in data["metadata"]


@pytest.mark.parametrize("argv", [
    ["control", "--scenario", "nope"],
    ["control", "--controller", "pid"],
    ["bench", "--controllers", "pid"],
])
def test_bad_choices_exit(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_scenario_choices_are_the_presets():
    from cstrctl.cli import SCENARIO_NAMES
    from cstrctl.simulation import SCENARIOS

    assert sorted(SCENARIO_NAMES) == sorted(SCENARIOS)


def test_control_runs_the_falling_branch(capsys):
    code = main(["control", "--scenario", "falling-branch", "--controller", "open-loop"])
    assert code == 0
    assert "scenario falling-branch" in capsys.readouterr().out


def test_control_help_lists_controllers(capsys):
    with pytest.raises(SystemExit):
        main(["control", "--help"])
    out = capsys.readouterr().out
    for name in ("nnmpc", "lmpc", "pi", "nmpc", "open-loop", "--model"):
        assert name in out
