"""Tests of cstrctl.workflow, cstrctl.reports and the `cstrctl run` command."""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys

import pytest

from cstrctl import cli, reports, workflow
from cstrctl.workflow import CONTROLLERS, ConfigError, RunConfig, load_config

IDENT_KEYS = ("nrmse_one_step_test", "nrmse_k_step_test", "nrmse_free_run_test")
BILLINGS_KEYS = ("n_outside", "n_lags", "passed")
LOOP_KEYS = ("iae", "ise", "tv_u", "max_overshoot", "u_min", "u_max", "failed_steps",
             "solve_ms_median", "solve_ms_p95")


# ------------------------------------------------------------------ configuration
def test_defaults_are_the_papers():
    c = RunConfig()
    assert (c.network.n_hidden, c.network.n_output_lags, c.network.n_input_lags) == (7, 2, 2)
    assert (c.controller.N1, c.controller.N2, c.controller.Nu, c.controller.rho) == \
        (1, 7, 2, 0.05)
    assert (c.data.n_samples, c.data.dt, c.seeds.data, c.seeds.test_data) == (8000, 0.2, 0, 1)
    assert c.plant.Cb1 == 24.9


def test_config_round_trip_through_toml(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('[plant]\nCb1 = 25\n[controller]\nN2 = 10\nrho = 0.1\n'
                    '[scenarios]\nnames = ["steps"]\n[network]\nsweep_hidden = [3, 5]\n')
    c = load_config(path)
    assert c.plant.Cb1 == 25.0 and isinstance(c.plant.Cb1, float)
    assert (c.controller.N2, c.controller.Nu, c.controller.rho) == (10, 2, 0.1)
    assert c.scenarios.names == ("steps",)
    assert c.network.sweep_hidden == (3, 5)
    assert RunConfig.from_dict(c.to_dict()) == c


def test_config_is_frozen():
    with pytest.raises(AttributeError):
        RunConfig().controller.N2 = 3


@pytest.mark.parametrize(("toml", "match"), [
    ("[controler]\nN2 = 7\n", r"unknown configuration section `controler`"),
    ("[controller]\nN3 = 7\n", r"unknown configuration key `controller.N3`"),
    ("[plant]\nk3 = 1.0\n", r"unknown configuration key `plant.k3`"),
    ("[controller]\nN2 = \"7\"\n", r"`controller.N2` must be an integer; got '7'"),
    ("[controller]\nN2 = 7.5\n", r"`controller.N2` must be an integer; got 7.5"),
    ("[controller]\nrho = \"a\"\n", r"`controller.rho` must be a number"),
    ("[controller]\nN2 = 1\nNu = 2\n", r"`controller.N2` must be >= `controller.Nu`"),
    ("[controller]\nrho = -1\n", r"`controller.rho` must be a number >= 0"),
    ("[controller]\nmethod = \"newton\"\n", r"`controller.method` must be one of"),
    ("[plant]\nCb1 = -1\n", r"`plant.Cb1` must be a finite number > 0"),
    ("[data]\nn_samples = 10\n", r"`data.n_samples` must be an integer >= 200"),
    ("[data]\nvalidation_fraction = 1.5\n", r"`data.validation_fraction` must be"),
    ("[data]\ntest_n_samples = 2000\n", r"`data.test_n_samples` = 2000 is too short"),
    ("[controller]\nnnmpc_model = \"best\"\n", r"needs `network.best_sample_time_multiple`"),
    ("[network]\nsweep_hidden = 7\n", r"`network.sweep_hidden` must be a list"),
    ("[network]\nsweep_hidden = [0]\n", r"`network.sweep_hidden` must be an integer >= 1"),
    ("[scenarios]\nnames = [\"nope\"]\n", r"`scenarios.names` must be one of"),
    ("[seeds]\ndata = -1\n", r"`seeds.data` must be an integer >= 0"),
    ("controller = 3\n", r"`controller` must be a table"),
    ("[controller\n", r"not valid TOML"),
])
def test_bad_config_names_the_key(tmp_path, toml, match):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    with pytest.raises(ConfigError, match=match):
        load_config(path)


@pytest.mark.parametrize("toml", ["[controller]\nN3 = 7\n", "[controller]\nN2 = \"7\"\n",
                                  "[controller]\nN2 = 1\n"])
def test_cli_bad_config_stops_before_any_work(tmp_path, monkeypatch, capsys, toml):
    def no_work(*args, **kwargs):
        raise AssertionError("a stage ran although the configuration is bad")

    monkeypatch.setattr(workflow, "run", no_work)
    monkeypatch.setattr(workflow, "stage_data", no_work)
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    out = tmp_path / "out"
    assert cli.main(["run", "--config", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "cstrctl run: error:" in err and "`controller.N" in err
    assert not out.exists()


def test_cli_missing_config_file(tmp_path, capsys):
    assert cli.main(["run", "--config", str(tmp_path / "none.toml"),
                     "--out", str(tmp_path / "out")]) == 2
    assert "No such file" in capsys.readouterr().err


def test_quick_config_is_smaller():
    full, quick = RunConfig(), RunConfig().quick()
    assert quick.data.n_samples < full.data.n_samples
    assert 0 < quick.scenarios.duration
    assert quick.controller == full.controller


# ------------------------------------------------------------- atomic outputs
def _only_data(monkeypatch):
    monkeypatch.setattr(workflow, "STAGES", ("stage_data",))


def test_interrupted_stage_leaves_no_report(tmp_path, monkeypatch):
    def broken(result, progress):
        raise KeyboardInterrupt

    monkeypatch.setattr(workflow, "stage_identification", broken)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        workflow.run(RunConfig().quick(), out, progress=False)
    assert list(out.iterdir()) == []  # no report.pdf, no summary, no temporary folder


def test_interrupted_report_leaves_no_report(tmp_path, monkeypatch):
    _only_data(monkeypatch)
    original = reports.Report.write

    def write_then_fail(self, folder, **kwargs):
        original(self, folder, **kwargs)
        assert not (tmp_path / "out" / "report.pdf").exists()
        raise OSError("disk full")

    monkeypatch.setattr(reports.Report, "write", write_then_fail)
    out = tmp_path / "out"
    with pytest.raises(OSError, match="disk full"):
        workflow.run(RunConfig().quick(), out, progress=False)
    assert list(out.iterdir()) == []


def test_partial_run_writes_pdf_summary_and_pngs(tmp_path, monkeypatch):
    _only_data(monkeypatch)
    summary = workflow.run(RunConfig().quick(), tmp_path, progress=False)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["data.png", "report.pdf", "steady-state-map.png", "summary.json"]
    assert summary["report"]["pages"] == ["title", "configuration", "steady-state-map",
                                          "data"]
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["config"] == RunConfig().quick().to_dict()
    assert on_disk["metadata"]["versions"]["numpy"]
    if shutil.which("pdfinfo"):
        assert _pdf_pages(tmp_path / "report.pdf") == 4


def test_steady_state_map_peak_and_gain_sign():
    from cstrctl import CSTR

    m = workflow.SteadyStateMap.from_plant(CSTR(), n_points=200)
    assert m.peak.Cb == pytest.approx(21.666, abs=1e-3)
    assert m.peak.w1 == pytest.approx(1.434, abs=1e-3)
    before, after = m.gain[m.w1 < m.peak.w1 - 0.05], m.gain[m.w1 > m.peak.w1 + 0.05]
    assert (before > 0).all() and (after < 0).all()
    assert m.gain[-1] == pytest.approx(-1.29, abs=0.02)


def test_report_table_formatting():
    assert reports._fmt(1.23456) == "1.235"
    assert reports._fmt(float("nan")) == "-"
    assert reports._fmt(3) == "3"
    assert reports._fmt(True) == "yes"
    assert reports._fmt(1.5e-6) == "1.500e-06"


def test_missing_tex_is_a_clear_error(monkeypatch, tmp_path):
    (tmp_path / "01_x.ipynb").write_text("{}")
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(reports.TeXNotFoundError,
                       match=r"(?s)xelatex, pandoc are missing.*apt-get install.*texlive-xetex"):
        reports.notebook_pdfs(tmp_path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------- the quick run
def _pdf_pages(path):
    info = subprocess.run(["pdfinfo", str(path)], capture_output=True, text=True,
                          check=True).stdout
    return int(next(line.split()[-1] for line in info.splitlines()
                    if line.startswith("Pages:")))


def expected_pages(config):
    """Title, configuration, steady-state map, data (figure 2), hidden-size sweep; per
    structure (paper, best, control) one-step (figures 4-5), k-step, free-run and
    correlation pages; identification and Billings tables; per scenario figures 7-8 and
    every controller; the closed-loop metrics table."""
    return 5 + 3 * 4 + 2 + 2 * len(config.scenarios.names) + 1


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick")
    done = subprocess.run([sys.executable, "-m", "cstrctl.cli", "run", "--quick", "--out",
                           str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return out, done


@pytest.mark.slow
def test_quick_run_summary_keys_are_present_and_finite(quick_run):
    out, done = quick_run
    summary = json.loads((out / "summary.json").read_text())
    assert done.stderr == ""  # no progress bar when stderr is not a terminal
    ident = summary["identification"]
    assert {"paper", "best"} <= set(ident)
    for structure in ident.values():
        for key in IDENT_KEYS:
            assert math.isfinite(structure[key]), key
        assert len(structure["billings"]) >= 5
        for test in structure["billings"].values():
            assert set(BILLINGS_KEYS) <= set(test)
            assert isinstance(test["passed"], bool)
            assert test["n_lags"] > 0 and 0 <= test["n_outside"] <= test["n_lags"]
    loops = summary["closed_loop"]
    assert set(loops) == set(RunConfig().scenarios.names)
    for runs in loops.values():
        assert list(runs) == list(CONTROLLERS)
        for metrics in runs.values():
            for key in LOOP_KEYS:
                assert math.isfinite(metrics[key]), key


@pytest.mark.slow
def test_quick_run_pdf_and_figures(quick_run):
    out, _ = quick_run
    summary = json.loads((out / "summary.json").read_text())
    n_pages = expected_pages(RunConfig().quick())
    # title, configuration, map, data, sweep, 4 pages for each of 3 models, 2 tables,
    # 2 pages for each of 5 scenarios, the metrics table
    assert n_pages == 30
    assert summary["report"]["n_pages"] == n_pages == len(summary["report"]["pages"])
    if shutil.which("pdfinfo"):
        assert _pdf_pages(out / "report.pdf") == n_pages
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert "data.png" in pngs and "steady-state-map.png" in pngs
    assert all((out / name).stat().st_size > 1000 for name in pngs)
    assert not [p for p in out.iterdir() if p.name.startswith(".cstrctl-run-")]
