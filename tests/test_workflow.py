"""Tests of cstrctl.workflow, cstrctl.reports and the `cstrctl run` command."""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import json
import logging
import math
import shutil
import subprocess
import types
import warnings

import numpy as np
import pytest

from cstrctl import cli, narx, notebook_pdfs, reports, workflow
from cstrctl._constants import CONTROLLERS, DEFAULT_METHOD, SCENARIOS
from cstrctl._validate import check_int
from cstrctl.controllers import (
    LinearMPCConfig,
    MPCConfig,
    NMPCConfig,
    NNMPCConfig,
    OpenLoop,
    ReachabilityWarning,
)
from cstrctl.data import IdentificationConfig, IODataset
from cstrctl.plant import CSTR, CSTRParams
from cstrctl.reports._pages import _fmt
from cstrctl.scenarios import mismatch_scenario
from cstrctl.simulation import Scenario, run_closed_loop, scenario
from cstrctl.validation import SteadyStateCheck, correlation_tests
from cstrctl.workflow import ConfigError, RunConfig, load_config, outputs, stages

IDENT_KEYS = ("nrmse_one_step_test", "nrmse_k_step_test", "nrmse_free_run_test")
BILLINGS_KEYS = ("n_outside", "n_lags", "passed")
LOOP_KEYS = ("iae", "ise", "tv_u", "max_overshoot", "u_min", "u_max", "failed_steps",
             "solve_ms_median", "solve_ms_p95")
#: Closed-loop summary keys at the setpoints the true plant can hold (may be null).
REACHABLE_KEYS = ("max_abs_offset_reachable", "n_unreachable", "n_unsettled_reachable",
                  "max_settling_time_reachable")


# ------------------------------------------------------------------ configuration
def test_defaults_are_the_papers():
    c = RunConfig()
    paper = c.models.paper.params
    assert (paper["hidden_layer_size"], paper["n_output_lags"], paper["n_input_lags"]) == \
        (7, 2, 2)
    for mpc in (c.mpc, c.nnmpc, c.nmpc, c.lmpc):
        assert (mpc.N1, mpc.N2, mpc.Nu, mpc.rho) == (1, 7, 2, 0.05)
    assert (c.data.n_samples, c.data.dt, c.data.seed, c.test_data.seed) == (8000, 0.2, 0, 1)
    assert c.plant.Cb1 == 24.9
    assert c.nnmpc.method == c.nmpc.method == DEFAULT_METHOD
    assert c.models.nnmpc == "control"


def test_defaults_are_the_library_presets():
    c = RunConfig()
    assert RunConfig.from_dict({}) == c == load_config(None)
    assert dict(c.models.paper.params) == {**narx.PAPER_PARAMS, "random_state": 0}
    assert dict(c.models.best.params) == {**narx.BEST_PARAMS, "random_state": 0}
    assert dict(c.models.control.params) == {**narx.CONTROL_PARAMS, "random_state": 0}
    assert c.best_data == IdentificationConfig(**narx.BEST_DATA)
    assert c.control_data == IdentificationConfig(**narx.CONTROL_DATA[1])
    assert c.mpc == MPCConfig() and c.nnmpc == NNMPCConfig() and c.nmpc == NMPCConfig()
    assert c.lmpc == LinearMPCConfig()


def test_config_round_trip_through_toml(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('[plant]\nCb1 = 25\n[mpc]\nN2 = 10\nrho = 0.1\n'
                    '[scenarios]\nnames = ["steps"]\n[sweep]\nhidden_sizes = [3, 5]\n'
                    '[models.control]\ninput_blocks = [[5, 10], [5, 40]]\n')
    c = load_config(path)
    assert c.plant.Cb1 == 25.0 and isinstance(c.plant.Cb1, float)
    assert (c.nnmpc.N2, c.nnmpc.Nu, c.nnmpc.rho) == (10, 2, 0.1)
    assert c.scenarios.names == ("steps",)
    assert c.sweep.hidden_sizes == (3, 5)
    assert c.models.control.params["input_blocks"] == ((5, 10), (5, 40))
    assert RunConfig.from_dict(c.to_dict()) == c
    assert json.loads(json.dumps(c.to_dict())) == c.to_dict()


def test_config_is_frozen():
    with pytest.raises(AttributeError):
        RunConfig().nnmpc.N2 = 3
    with pytest.raises(TypeError):
        RunConfig().models.paper.params["hidden_layer_size"] = 3


def test_sections_build_on_earlier_sections():
    c = RunConfig.from_dict({"plant": {"u_max": 3.5}, "data": {"dt": 0.1, "hold_max": 15.0},
                             "mpc": {"N2": 9}, "nnmpc": {"Nu": 3}})
    for record in (c.data, c.test_data, c.best_data, c.control_data):
        assert record.params == c.plant and record.u_max == 3.5 and record.dt == 0.1
    assert c.data.hold_max == c.test_data.hold_max == c.best_data.hold_max == 15.0
    assert c.control_data.hold_max == 100.0  # the long-hold record keeps its own
    assert (c.test_data.n_samples, c.test_data.seed) == (10_000, 1)
    for mpc in (c.nnmpc, c.nmpc, c.lmpc):
        assert (mpc.N2, mpc.u_max, mpc.dt) == (9, 3.5, 0.1)
    assert (c.nnmpc.Nu, c.nmpc.Nu) == (3, 2)


def test_replace_goes_through_the_sections():
    c = RunConfig().replace(plant={"u_max": 3.0}, data={"noise_std": 0.01})
    assert c.lmpc.u_max == c.test_data.u_max == 3.0 and c.test_data.noise_std == 0.01
    assert c.replace(plant={"u_max": 4.0}) == RunConfig().replace(data={"noise_std": 0.01})
    assert RunConfig().replace(nnmpc=NNMPCConfig(method="trf")).nnmpc.method == "trf"
    assert RunConfig().replace(mpc={"N2": 10}, nnmpc={"N2": 8}).nnmpc.N2 == 8
    with pytest.raises(ConfigError, match=r"`nnmpc` differs from the run"):
        RunConfig().replace(nnmpc=NNMPCConfig(dt=0.1))
    with pytest.raises(ConfigError, match=r"unknown configuration section `controller`"):
        RunConfig().replace(controller={"N2": 10})


def test_direct_construction_must_agree_with_the_run():
    with pytest.raises(ConfigError, match=r"`data.params` must be the run's `plant`"):
        RunConfig(plant=CSTRParams(Cb1=26.0))
    with pytest.raises(ConfigError, match=r"`nnmpc.dt` must be the run's `data.dt`"):
        RunConfig(nnmpc=NNMPCConfig(dt=0.1))
    with pytest.raises(ConfigError, match=r"`pi` must be a PISettings; got dict"):
        RunConfig(pi={"tau_c": 3.0})


BAD_CONFIGS = [
    ("[controler]\nN2 = 7\n", r"unknown configuration section `controler`; known sections: "
                               r"plant, data"),
    ("[mpc]\nN3 = 7\n", r"unknown configuration key `mpc.N3`; known keys of \[mpc\]: N1, N2"),
    ("[plant]\nk3 = 1.0\n", r"unknown configuration key `plant.k3`"),
    ("[models.paper]\nhidden = 7\n", r"unknown configuration key `models.paper.hidden`; "
                                      r"known keys of \[models.paper\]: activation, alpha"),
    ("[models.pappr]\nhidden_layer_size = 7\n", r"unknown configuration key `models.pappr`"),
    ("[sweep.model]\nhidden_layer_size = 7\n",
     r"unknown configuration key `sweep.model.hidden_layer_size`"),
    ("[mpc]\nN2 = \"7\"\n", r"`mpc.N2` must be an integer; got '7'"),
    ("[mpc]\nN2 = 7.5\n", r"`mpc.N2` must be an integer; got 7.5"),
    ("[mpc]\nrho = \"a\"\n", r"`mpc.rho` must be a number; got 'a'"),
    ("[mpc]\nN2 = 1\nNu = 2\n", r"`mpc.Nu` must be <= `mpc.N2`; got Nu=2, N2=1"),
    ("[nnmpc]\nN2 = 1\n", r"`nnmpc.Nu` must be <= `nnmpc.N2`"),
    ("[mpc]\nrho = -1\n", r"`mpc.rho` must be a finite number >= 0; got -1.0"),
    ("[mpc]\ndt = 0.1\n", r"`mpc.dt` cannot be set in \[mpc\]: the run takes it from "
                           r"`data.dt`"),
    ("[nnmpc]\nu_max = 3.0\n", r"`nnmpc.u_max` cannot be set .* from `plant.u_max`"),
    ("[test_data]\ndt = 0.1\n", r"`test_data.dt` cannot be set .* from `data.dt`"),
    ("[data]\nparams = 1\n", r"`data.params` cannot be set .* from `plant`"),
    ("[nnmpc]\nmethod = \"newton\"\n", r"`nnmpc.method` must be one of"),
    ("[nmpc]\nsubsteps = 0\n", r"`nmpc.substeps` must be an integer >= 1; got 0"),
    ("[lmpc]\noperating_input = -1\n", r"`lmpc.operating_input` must be a finite number"),
    ("[plant]\nCb1 = -1\n", r"`plant.Cb1` must be a finite number > 0"),
    ("[plant]\nu_min = 5\n", r"\[plant\] input bounds must satisfy"),
    ("[data]\nn_samples = 10\n", r"`data.n_samples` = 10 is too short to validate the paper"),
    ("[data]\nexcitation = \"chirp\"\n", r"`data.excitation` must be one of"),
    ("[data]\nhold_min = 30.0\n", r"`data.hold_min` must not exceed `data.hold_max`"),
    ("[data]\nx0 = [1.0]\n", r"`data.x0` must have shape \(2,\)"),
    ("[data]\nu_max = 5.0\n", r"\[data\] the input range \[0.0, 5.0\] must lie within"),
    ("[validation]\nvalidation_fraction = 1.5\n", r"`validation.validation_fraction` must be"),
    ("[validation]\nk = 0\n", r"`validation.k` must be an integer >= 1"),
    ("[test_data]\nn_samples = 2000\n", r"`test_data.n_samples` = 2000 is too short"),
    ("[control_data]\nn_samples = 4000\n", r"`control_data.n_samples` = 4000 is too short "
                                            r"to validate the control model"),
    ("[models]\nnnmpc = \"best\"\n", r"needs `models.best.sample_time_multiple` = 1"),
    ("[models]\nnnmpc = \"worst\"\n", r"`models.nnmpc` must be one of \('paper'"),
    ("[models.paper]\nhidden_layer_size = 0\n",
     r"`models.paper.hidden_layer_size` must be an integer >= 1; got 0"),
    ("[models.paper]\nloss = \"l1\"\n", r"`models.paper.loss` must be one of"),
    ("[models.control]\ninput_blocks = [0, 50]\n", r"\[models.control\] `n_blocks` must be"),
    ("[models.best]\nalpha = \"x\"\n", r"`models.best.alpha` must be a number"),
    ("[nnmpc]\nn_output_lags = 3\n", r"`nnmpc.n_output_lags` = 3 differs from "
                                      rf"`models.control.n_output_lags` = "
                                      rf"{narx.CONTROL_PARAMS['n_output_lags']}"),
    ("[sweep]\nhidden_sizes = 7\n", r"`sweep.hidden_sizes` must be a list"),
    ("[sweep]\nhidden_sizes = [0]\n", r"`sweep.hidden_sizes` must be an integer >= 1"),
    ("[sweep]\nlag_orders = [2, 2]\n", r"`sweep.lag_orders` must be a list of "
                                        r"\[n_output_lags, n_input_lags\] pairs"),
    ("[sweep]\ncriterion = \"aic\"\n", r"`sweep.criterion` must be one of"),
    ("[sweep.model]\nactivation = \"relu\"\n", r"`sweep.model.activation` must be one of"),
    ("[pi]\ntau_c = 0\n", r"`pi.tau_c` must be a finite number > 0"),
    ("[pi]\nanti_windup = \"clamp\"\n", r"`pi.anti_windup` must be one of"),
    ("[scenarios]\nnames = [\"nope\"]\n", r"`scenarios.names` must be one of"),
    ("[scenarios]\nnames = [\"steps\", \"steps\"]\n", r"`scenarios.names` must be a list "
                                                      r"without repetitions"),
    ("[scenarios]\nmismatch = [{kk = 1.1}]\n", r"`scenarios.mismatch` entry 0 .*names must "
                                                r"be among \('k1'"),
    ("[scenarios]\nmismatch = [{k1 = 1.1}, {Cb1 = 1.6}]\n",
     r"`scenarios.mismatch` entry 1 .*must lie in the open interval \(0.5, 1.5\); got 1.6"),
    ("[scenarios]\nmismatch = [{k1 = 0.5}]\n", r"`scenarios.mismatch` entry 0 .*open interval"),
    ("[scenarios]\nmismatch = [{k1 = \"x\"}]\n", r"`scenarios.mismatch` entry 0 "),
    ("[scenarios]\nmismatch = [{k1 = 1.1}, {k1 = 1.1}]\n",
     r"`scenarios.mismatch` must be a list without repetitions"),
    ("[scenarios]\nmismatch = {k1 = 1.1}\n", r"`scenarios.mismatch` must be a list"),
    ("[scenarios]\nmismatch_hold = 0\n", r"`scenarios.mismatch_hold` must be a finite"),
    ("[scenarios]\nmismatch_hold = 1e9\n", r"`scenarios.mismatch` case 'k1 x1.1' gives no "
                                             r"valid scenario: `hold` must be <="),
    ("[data]\nseed = -1\n", r"`data.seed` must be an integer >= 0"),
    ("mpc = 3\n", r"`mpc` must be a table"),
    ("models = {paper = 3}\n", r"`models.paper` must be a table"),
    ("[mpc\n", r"not valid TOML"),
]


@pytest.mark.parametrize(("toml", "match"), BAD_CONFIGS)
def test_bad_config_names_the_key(tmp_path, toml, match):
    path = tmp_path / "bad.toml"
    path.write_text(toml)
    with pytest.raises(ConfigError, match=match) as info:
        load_config(path)
    assert str(info.value).startswith(f"{path}: ")


@pytest.mark.parametrize("content", [b"[plant]\nCb1 = 25\n\xff\xfe\n", b"\x89PNG\r\n\x1a\n\x00"])
def test_config_that_is_not_utf8_names_the_file(tmp_path, content):
    path = tmp_path / "binary.toml"
    path.write_bytes(content)
    with pytest.raises(ConfigError, match=rf"{path}: not a UTF-8 text file"):
        load_config(path)


@pytest.mark.parametrize("toml", ["[mpc]\nN3 = 7\n", "[mpc]\nN2 = \"7\"\n",
                                  "[mpc]\nN2 = 1\n"])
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
    assert "cstrctl run: error:" in err and "`mpc.N" in err
    assert not out.exists()


def test_cli_missing_config_file(tmp_path, capsys):
    assert cli.main(["run", "--config", str(tmp_path / "none.toml"),
                     "--out", str(tmp_path / "out")]) == 2
    assert "No such file" in capsys.readouterr().err


def test_quick_config_is_smaller():
    full, quick = RunConfig(), RunConfig().quick()
    assert quick.data.n_samples < full.data.n_samples
    assert 0 < quick.scenarios.duration
    for name in ("mpc", "nnmpc", "nmpc", "lmpc", "pi"):
        assert getattr(quick, name) == getattr(full, name)
    assert quick.models.control == full.models.control


# ------------------------------------------------- bounds that protect the machine
# A value that cannot run in reasonable time or memory; the library objects bound them
# (cstrctl._validate.check_int's `maximum`): the loader must name the key before any work.
HUGE = [("mpc", "N2", 10**9), ("nnmpc", "max_iter", 10**9), ("data", "n_samples", 10**12),
        ("test_data", "n_samples", 10**12), ("models.paper", "hidden_layer_size", 10**9),
        ("models.control", "horizon", 10**9), ("sweep", "hidden_sizes", [10**9])]


def _nested(section, table):
    out = table
    for part in reversed(section.split(".")):
        out = {part: out}
    return out


@pytest.mark.parametrize(("section", "key", "value"), HUGE)
def test_huge_value_is_a_config_error_naming_the_key(tmp_path, monkeypatch, capsys, section,
                                                     key, value):
    path = tmp_path / "huge.toml"
    path.write_text(_toml(_nested(section, {key: value})))
    with pytest.raises(ConfigError, match=rf"`{section}.{key}` must be an integer .*<= \d+"):
        load_config(path)
    monkeypatch.setattr(workflow, "stage_data", _no_work)
    assert cli.main(["run", "--config", str(path), "--out", str(tmp_path / "out")]) == 2
    assert f"`{section}.{key}`" in capsys.readouterr().err


def _no_work(*args, **kwargs):
    raise AssertionError("a stage ran")


def test_a_library_bound_becomes_a_config_error(tmp_path, monkeypatch):
    """The mechanism, with a bound declared the library's way (check_int's maximum)."""
    original = MPCConfig.__post_init__

    def bounded(self):
        original(self)
        check_int("N2", self.N2, minimum=1, maximum=1000)

    monkeypatch.setattr(MPCConfig, "__post_init__", bounded)
    path = tmp_path / "huge.toml"
    path.write_text("[mpc]\nN2 = 1000000000\n")
    with pytest.raises(ConfigError, match=r"huge.toml: `mpc.N2` must be an integer "
                                          r"1 <= n <= 1000 .*; got 1000000000"):
        load_config(path)


def test_scenario_length_is_checked_by_the_scenario(monkeypatch):
    original = Scenario.__post_init__

    def bounded(self):
        check_int("n_samples", self.n_samples, minimum=1, maximum=10**7)
        original(self)

    monkeypatch.setattr(Scenario, "__post_init__", bounded)
    with pytest.raises(ConfigError, match=r"`scenarios.duration` = 1000000000.0 s at "
                                          r"`data.dt` = 0.2 s gives 5000000000 samples: "
                                          r"`n_samples` must be an integer 1 <= n <= 10000000"):
        RunConfig.from_dict({"scenarios": {"duration": 1e9}})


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
    assert summary["report"]["pages"] == ["findings", "title", "configuration",
                                          "steady-state-map", "data"]
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["config"] == RunConfig().quick().to_dict()
    assert on_disk["metadata"]["versions"]["numpy"]
    if shutil.which("pdfinfo"):
        assert _pdf_pages(tmp_path / "report.pdf") == 5


def test_report_table_formatting():
    assert _fmt(1.23456) == "1.235"
    assert _fmt(float("nan")) == "-"
    assert _fmt(3) == "3"
    assert _fmt(True) == "yes"
    assert _fmt(1.5e-6) == "1.500e-06"


def test_missing_tex_is_a_clear_error(monkeypatch, tmp_path):
    (tmp_path / "01_x.ipynb").write_text("{}")
    monkeypatch.setattr(shutil, "which", lambda name: None)
    with pytest.raises(notebook_pdfs.TeXNotFoundError,
                       match=r"(?s)xelatex, pandoc are missing.*apt-get install.*texlive-xetex"):
        notebook_pdfs.notebook_pdfs(tmp_path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------- the quick run
def _pdf_pages(path):
    info = subprocess.run(["pdfinfo", str(path)], capture_output=True, text=True,
                          check=True).stdout
    return int(next(line.split()[-1] for line in info.splitlines()
                    if line.startswith("Pages:")))


def expected_pages(config):
    """Findings, title, configuration, steady-state map, data (figure 2), hidden-size
    sweep; per structure (paper, best, control) one-step (figures 4-5), k-step, free-run
    and correlation pages; identification and Billings tables and the page on which model
    controls; per scenario figures 7-8 and every controller; the closed-loop metrics
    tables of the nominal and (when there are any) of the mismatch scenarios."""
    return 6 + 3 * 4 + 3 + 2 * (len(config.scenarios.names) + len(config.scenarios.mismatch)) \
        + 1 + bool(config.scenarios.mismatch)


# the `quick_run` fixture (one `cstrctl run --quick` per session) is in conftest.py


@pytest.mark.slow
def test_quick_run_summary_keys_are_present_and_finite(quick_run):
    out, done = quick_run
    summary = json.loads((out / "summary.json").read_text())
    # no progress bar when stderr is not a terminal: one log line per stage, then warnings
    lines = done.stderr.splitlines()
    stages = [line for line in lines if line.startswith("cstrctl run: ")]
    assert [line.split()[2] for line in stages] == [
        *(stage.removeprefix("stage_") for stage in workflow.STAGES), "report"]
    assert all(line.endswith(" s") for line in stages)
    assert lines[len(stages):] == [f"warning: {w}" for w in summary["warnings"]]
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
    assert set(loops) == {*RunConfig().scenarios.names, "mismatch k1 x1.1", "mismatch Cb1 x0.9"}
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
    # findings, title, configuration, map, data, sweep, 4 pages for each of 3 models, 2
    # tables and a text page, 2 pages for each of 5 scenarios and 2 mismatch scenarios,
    # the metrics tables of the nominal and the mismatch scenarios
    assert n_pages == 37
    assert summary["report"]["n_pages"] == n_pages == len(summary["report"]["pages"])
    if shutil.which("pdfinfo"):
        assert _pdf_pages(out / "report.pdf") == n_pages
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert "data.png" in pngs and "steady-state-map.png" in pngs
    assert all((out / name).stat().st_size > 1000 for name in pngs)
    assert not [p for p in out.iterdir() if p.name.startswith(".cstrctl-run-")]


# ------------------------------------------- every parameter reaches its object
def _toml(mapping, prefix=()):
    """A TOML document of nested tables (scalars, lists), enough for these tests."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):  # an inline table (inside a list)
            return "{" + ", ".join(f"{k} = {value(x)}" for k, x in v.items()) + "}"
        return repr(v)

    scalars = {k: v for k, v in mapping.items() if not isinstance(v, dict)}
    lines = [f"[{'.'.join(prefix)}]"] if prefix and scalars else []
    lines += [f"{k} = {value(v)}" for k, v in scalars.items()]
    for k, v in mapping.items():
        if isinstance(v, dict):
            lines.append(_toml(v, (*prefix, k)))
    return "\n".join(lines) + "\n"


def _configurable_keys(sections=None, prefix=""):
    """Every key a TOML file may set, as 'section.key' paths."""
    sections = workflow.SECTIONS if sections is None else sections
    out = []
    for name, section in sections.items():
        out += [f"{prefix}{name}.{key}" for key in section.keys]
        out += _configurable_keys(section.children, f"{prefix}{name}.")
    return out


#: A changed, valid value for every key of the records, controllers and settings.
_RECORD_CHANGES = {"excitation": "prbs", "u_min": 0.5, "u_max": 3.5, "hold_min": 4.0,
                   "hold_max": 18.0, "x0": [30.0, 21.0], "output_limits": [19.0, 23.0],
                   "n_drop": 3, "noise_std": 0.01}
_MPC_CHANGES = {"N1": 2, "N2": 8, "Nu": 3, "rho": 0.1, "du_max": 0.5, "strict": True}
_CHANGES = {
    "plant": {"Cb1": 26.0, "Cb2": 0.2, "k1": 1.2, "k2": 0.9, "w2": 0.12, "u_min": 0.1,
              "u_max": 3.9, "h_min": 0.01},
    "data": {**_RECORD_CHANGES, "excitation": "aprbs", "n_samples": 9000, "dt": 0.25,
             "seed": 5},
    "test_data": {**_RECORD_CHANGES, "n_samples": 12_000, "seed": 7},
    "best_data": {**_RECORD_CHANGES, "n_samples": 90_000, "seed": 8},
    "control_data": {**_RECORD_CHANGES, "hold_max": 90.0, "n_samples": 40_000, "seed": 20},
    "validation": {"k": 5, "max_lag": 20, "confidence": 0.9, "alpha": 0.1,
                   "validation_fraction": 0.3, "noise_std": 0.03},
    "models": {"nnmpc": "paper", "control_fits": 3},
    "sweep": {"hidden_sizes": [4, 6], "lag_orders": [[3, 3]], "criterion": "val_k_step",
              "k": 5, "random_state": 2},
    "mpc": _MPC_CHANGES,
    "nnmpc": {**_MPC_CHANGES, "method": "trf", "max_iter": 40, "tol": 1e-5,
              "bias_correction": "parallel", "matlab_iterations": 3, "matlab_alpha": 0.01,
              **{key: narx.CONTROL_PARAMS[key]
                 for key in ("n_output_lags", "n_input_lags", "input_delay")},
              "state_noise": 2e-4, "disturbance_noise": 2e-3, "measurement_noise": 1e-3,
              "input_disturbance_noise": 2e-6, "input_disturbance_time": 10.0,
              "peak_margin": 0.08},
    "nmpc": {**_MPC_CHANGES, "method": "trf", "substeps": 3, "max_iter": 90, "tol": 1e-6,
             "peak_margin": 0.08},
    "lmpc": {**_MPC_CHANGES, "operating_input": 1.2, "state_noise": 2e-4,
             "disturbance_noise": 2e-2, "measurement_noise": 2e-3, "eps_abs": 1e-5,
             "eps_rel": 1e-5, "max_iter": 5000, "peak_margin": 0.08, "qp_interface": "cvxpy"},
    "pi": {"w1": 1.2, "tau_c": 3.0, "anti_windup": "back-calculation", "tracking_time": 5.0,
           "strict": True},
    "scenarios": {"names": ["near-peak", "steps"], "duration": 30.0, "seed": 4,
                  "mismatch": [{"k2": 0.9}, {"w2": 1.1, "k1": 0.95}], "mismatch_hold": 30.0,
                  "custom": [{"name": "mine", "setpoints": [21.0, 20.5], "hold": 10.0,
                              "noise_std": 0.01}]},
}
#: Two candidates per NARXModel parameter: the first that differs from the preset is used.
_NARX_CHANGES = {
    "n_output_lags": (3, 4), "n_input_lags": (3, 4), "input_delay": (1, 2),
    "hidden_layer_size": (5, 6), "activation": ("logistic", "tanh"), "alpha": (1e-3, 1e-2),
    "loss": ("k_step", "one_step"), "horizon": (5, 6), "window_stride": (2, 3),
    "sample_time_multiple": (2, 3), "init_max_iter": (150, 160), "max_nfev": (150, 160),
    "multistep_max_nfev": (50, 55), "tol": (1e-7, 1e-6), "early_stopping": (True, False),
    "validation_fraction": (0.2, 0.3), "n_iter_no_change": (5, 6),
    "validation_metric": ("free_run", "loss"), "difference_inputs": (True, False),
    "predict_increment": (True, False), "solver": ("normal", "minpack"),
    "input_blocks": ([10, 20], [[5, 10], [5, 40]]), "random_state": (3, 4),
    "input_filters": ([50.0], [20.0, 50.0]), "filter_length": (150, 160), "n_init": (2, 3),
    "focus_region": ([0.4, 18.5], [0.5, 19.0]), "focus_weight": (50.0, 60.0),
    "input_tanks": ([[20.0, 0.1]], [[10.0, 0.1], [20.0, 0.1]]), "tank_length": (150, 160),
    "output_floor": (15.0, 16.0)}
#: Other sections a case needs to stay valid.
_EXTRA = {"models.control.sample_time_multiple": {"models": {"nnmpc": "paper"}},
          # input filters need one-step training until _training forms them
          "models.control.input_filters": {"models": {"control": {"loss": "one_step"}}},
          # the focus weights the one-step fit only
          "models.control.focus_region": {"models": {"control": {"loss": "one_step"}}},
          "models.control.output_floor": {"models": {"control": {"loss": "one_step"}}},
          # the multi-step losses need the preset's one-step weighting removed
          "models.control.loss": {"models": {"control": {"focus_region": [],
                                                         "output_floor": []}}}}
#: Small runs: one scenario, one hidden size (unless the case changes them).
_SMALL = {"scenarios": {"names": ["steps"]}, "sweep": {"hidden_sizes": [3]}}


def _case_value(path):
    section, key = path.rsplit(".", 1)
    if section.startswith(("models.", "sweep.model")):
        preset = RunConfig()
        for part in section.split("."):
            preset = getattr(preset, part)
        current = preset.resolved()[key]
        return next(v for v in _NARX_CHANGES[key] if _tuples(v) != current)
    return _CHANGES[section][key]


def _tuples(value):
    return tuple(_tuples(v) for v in value) if isinstance(value, list | tuple) else value


CASES = _configurable_keys()


def test_every_configurable_key_has_a_case():
    assert len(CASES) == len(set(CASES)) > 150
    for path in CASES:
        _case_value(path)  # a changed value is known


class _Recorder:
    """Fast stand-ins for the expensive calls of the stages, recording what they get."""

    def __init__(self, monkeypatch):
        self.records, self.fits, self.validations, self.controllers, self.loops = \
            [], [], [], {}, []
        stages = importlib.import_module("cstrctl.workflow.stages")
        rec = self

        def record(config, progress=False):
            rec.records.append(config)
            n = config.n_samples
            return IODataset(u=np.zeros(n), y=np.zeros(n), dt=config.dt)

        def fit(model, data, y=None, *, dt=None):
            model.fitted_with_ = model.get_params()
            model.dt_ = data.dt * model.sample_time_multiple
            model.regressor_ = types.SimpleNamespace(n_params_=0)
            rec.fits.append(model)
            return model

        def controller(name):
            def make(*args, **kwargs):
                rec.controllers[name] = (args, kwargs)
                return name
            return make

        # the stand-ins record in this process, in the order of the tasks
        monkeypatch.setattr(stages, "N_WORKERS", 1)
        monkeypatch.setattr(stages, "generate_identification_data", record)
        monkeypatch.setattr(narx.NARXModel, "fit", fit)
        monkeypatch.setattr(narx.NARXModel, "score_record",
                            lambda self, u, y, k=7: dict.fromkeys(
                                ("one_step", "k_step", "free_run"), 0.0))
        monkeypatch.setattr(stages, "validate_model", lambda model, records, **kwargs:
                            rec.validations.append((model, records, kwargs)))
        # every model rests where the plant does unless a case says otherwise
        self.steady_verdict = "passed"
        monkeypatch.setattr(stages, "check_steady_states", lambda model, plant, grid:
                            types.SimpleNamespace(verdict=rec.steady_verdict))
        monkeypatch.setattr(stages.SteadyStateMap, "from_plant", classmethod(
            lambda cls, plant, n_points=400: None))
        for name in ("NNMPC", "IdealNMPC", "LinearMPC", "OpenLoop"):
            monkeypatch.setattr(stages, name, controller(name))
        monkeypatch.setattr(stages, "PIController",
                            types.SimpleNamespace(simc=controller("PIController.simc")))
        monkeypatch.setattr(stages, "run_closed_loop", lambda plant, controller, sc:
                            rec.loops.append((plant, controller, sc))
                            or types.SimpleNamespace(metadata={}))

    def config(self, name):
        """The config (or the keywords) the controller `name` received."""
        args, kwargs = self.controllers[name]
        return args[-1] if args and not kwargs else kwargs


def _received(path, rec, result):
    """Every value the objects configured by `path` received."""
    section, key = path.rsplit(".", 1)
    records = dict(zip(("data", "test_data", "best_data", "control_data",
                        "control_validation"), rec.records, strict=True))
    mpcs = {"nnmpc": rec.config("NNMPC"), "nmpc": rec.config("IdealNMPC"),
            "lmpc": rec.config("LinearMPC")}
    plants = [rec.controllers[n][0][0] for n in ("LinearMPC", "IdealNMPC")] + \
        [rec.controllers["PIController.simc"][0][0]] + [plant for plant, _, _ in rec.loops]
    pi, open_loop = rec.config("PIController.simc"), rec.config("OpenLoop")
    sweep_fits = [m for m in rec.fits if all(m is not v for v in result.models.values())]
    if section == "plant":
        got = [getattr(r.params, key) for r in records.values()]
        got += [getattr(p.params, key) for p in plants]
        if key in ("u_min", "u_max"):
            got += [getattr(r, key) for r in records.values()]
            got += [getattr(c, key) for c in mpcs.values()] + [open_loop[key]]
        return got
    if section in records:
        if section == "control_data" and key in ("n_samples", "seed"):
            v = records["control_validation"]
            return [getattr(records[section], key),
                    v.n_samples * 5 if key == "n_samples" else v.seed - 1]
        targets = [section] + (["control_validation"] if section == "control_data" else [])
        if section == "data" and key not in ("n_samples", "seed"):
            targets = [n for n in records if not (n.startswith("control") and key == "hold_max")]
        got = [getattr(records[n], key) for n in targets]
        if key == "dt":
            got += [c.dt for c in mpcs.values()] + [pi["dt"], open_loop["dt"]]
            got += [sc.dt for _, _, sc in rec.loops]
        return got
    if section == "validation":
        if key == "noise_std":  # the noisy copy of the test record
            return [records["test_noisy"].metadata["noise_std"]
                    for _, records, _ in rec.validations if "test_noisy" in records]
        if key == "validation_fraction":  # the paper's and the best model's split
            return [records["validation"].n_samples
                    / (records["training"].n_samples + records["validation"].n_samples)
                    for _, records, _ in rec.validations[:2]]
        got = [kwargs[key] for _, _, kwargs in rec.validations]
        return got + ([row["k"] for row in result.sweep.rows] if key == "k" else [])
    if section == "models" and key == "control_fits":  # every fit failed the check
        control = result.models["control"]
        tried = [m for m in rec.fits if m.input_tanks == control.input_tanks]
        assert control is tried[0] and [m.random_state for m in tried] == list(range(len(tried)))
        return [len(tried)]
    if section == "models" and key == "nnmpc":
        model = rec.controllers["NNMPC"][0][0]
        return [name for name, m in result.models.items() if m is model]
    if section.startswith("models."):
        return [result.models[section.split(".")[1]].fitted_with_[key]]
    if section == "sweep.model":
        return [m.fitted_with_[key] for m in sweep_fits]
    if section == "sweep":
        if key == "hidden_sizes":
            return [tuple(sorted({m.hidden_layer_size for m in sweep_fits}))]
        if key == "lag_orders":
            return [tuple(sorted({(m.n_output_lags, m.n_input_lags) for m in sweep_fits}))]
        if key == "random_state":
            return [m.random_state for m in sweep_fits]
        return [getattr(result.sweep, key)] if key == "criterion" else \
            [row["k"] for row in result.sweep.rows]
    if section == "mpc":
        return [getattr(c, key) for c in mpcs.values()]
    if section in mpcs:
        return [getattr(mpcs[section], key)]
    if section == "pi":
        return [pi[key]]
    assert section == "scenarios"
    mismatch = [sc for _, _, sc in rec.loops[::len(CONTROLLERS)] if sc.plant_mismatch]
    if key == "names":
        return [tuple(sc.name for _, _, sc in rec.loops[::len(CONTROLLERS)]
                      if not sc.plant_mismatch)]
    if key == "mismatch":
        return [[sc.mismatch for sc in mismatch]]
    if key == "custom":
        tables = []
        for _, _, sc in rec.loops[::len(CONTROLLERS)]:
            if sc.name in SCENARIOS or sc.plant_mismatch:
                continue
            r = np.asarray(sc.reference)
            setpoints = [float(v) for i, v in enumerate(r) if i == 0 or v != r[i - 1]]
            tables.append({"name": sc.name, "setpoints": setpoints,
                           "hold": float(np.sum(r == r[0]) * sc.dt),
                           "noise_std": sc.noise_std})
        return [tables]
    if key == "mismatch_hold":
        return [sc.n_samples * sc.dt / 5 for sc in mismatch]
    if key == "duration":
        return [sc.n_samples * sc.dt for _, _, sc in rec.loops]
    return [sc.seed for _, _, sc in rec.loops]


@pytest.mark.parametrize("path", CASES)
def test_every_parameter_reaches_its_object(path, tmp_path, monkeypatch):
    value = _case_value(path)
    section, key = path.rsplit(".", 1)
    mapping = json.loads(json.dumps(_SMALL))
    for extra in (_EXTRA.get(path, {}), _nested(section, {key: value})):
        for name, table in extra.items():
            mapping[name] = {**mapping.get(name, {}), **table} if name != "models" else \
                _merge(mapping.get(name, {}), table)
    toml = tmp_path / "run.toml"
    toml.write_text(_toml(mapping))
    config = load_config(toml)
    rec = _Recorder(monkeypatch)
    if path == "models.control_fits":
        rec.steady_verdict = "failed"
    result = workflow.execute(config)
    got = _received(path, rec, result)
    assert got, path
    if section == "validation" and key == "validation_fraction":
        assert all(g == pytest.approx(value, abs=1e-3) for g in got), (path, got)
    elif section == "scenarios" and key in ("duration", "mismatch_hold"):
        assert all(g == pytest.approx(value) for g in got), (path, got)
    else:
        assert all(_tuples(g) == _tuples(value) for g in got), (path, got, value)


def _merge(a, b):
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) \
            else v
    return out


def test_default_run_builds_what_it_always_built(monkeypatch):
    """With the defaults every stage receives the library presets (the numbers of a default
    run depend only on these)."""
    rec = _Recorder(monkeypatch)
    result = workflow.execute(RunConfig().replace(scenarios={"names": ("steps",)}))
    assert [r.n_samples for r in rec.records] == [8000, 10_000, 100_000, 50_000, 10_000]
    assert [r.seed for r in rec.records] == [0, 1, 2, 10, 11]
    assert [r.hold_max for r in rec.records] == [20.0, 20.0, 20.0, 100.0, 100.0]
    for r in rec.records:
        assert r == IdentificationConfig(n_samples=r.n_samples, seed=r.seed,
                                         hold_max=r.hold_max)
    for name, preset in (("paper", narx.PAPER_PARAMS), ("best", narx.BEST_PARAMS),
                         ("control", narx.CONTROL_PARAMS)):
        assert result.models[name].fitted_with_ == \
            narx.NARXModel(**preset, random_state=0).get_params()
    assert result.sweep.model_params == {"input_delay": 0, "activation": "tanh",
                                         "alpha": 1e-4, "init_max_iter": 200,
                                         "max_nfev": 200}
    assert [r["hidden_layer_size"] for r in result.sweep.rows] == [1, 2, 3, 5, 7, 10, 15]
    assert rec.config("NNMPC") == NNMPCConfig() and rec.config("IdealNMPC") == NMPCConfig()
    assert rec.config("LinearMPC") == LinearMPCConfig()
    assert rec.controllers["NNMPC"][0][0] is result.models["control"]
    assert rec.config("PIController.simc") == {"dt": 0.2, "w1": 1.0, "tau_c": 2.0,
                                               "anti_windup": "conditional",
                                               "tracking_time": None, "strict": False}
    assert all(kwargs == {"k": 7, "max_lag": 25, "confidence": 0.95, "alpha": 0.05}
               for _, _, kwargs in rec.validations)


def test_an_empty_toml_array_unsets_a_preset_parameter(tmp_path):
    # TOML has no null: [] removes what the preset sets where the model's default is None
    path = tmp_path / "run.toml"
    path.write_text('[models.control]\ninput_tanks = []\nfocus_region = []\n'
                    'output_floor = []\ninput_blocks = [20, 50]\nloss = "k_step"\n')
    params = load_config(path).models.control.params
    assert params["input_tanks"] is None and params["focus_region"] is None
    assert params["output_floor"] is None and params["input_blocks"] == (20, 50)
    path.write_text('[models.control]\nhidden_layer_size = []\n')
    with pytest.raises(ConfigError, match=r"models\.control\.hidden_layer_size"):
        load_config(path)      # not a parameter whose default is None


def test_config_is_hashable():
    assert hash(RunConfig()) == hash(RunConfig.from_dict({}))
    c = RunConfig().replace(models={"control": {"input_blocks": [[5, 10], [5, 40]]}})
    assert c.models.control.params["input_blocks"] == ((5, 10), (5, 40))
    assert len({RunConfig(), RunConfig(), c}) == 2


# ---------------------------------- settings of functions that take keyword arguments
@pytest.mark.parametrize(("settings", "function", "own"), [
    (workflow.ValidationSettings(), "cstrctl.validation:validate_model",
     ("validation_fraction", "noise_std")),
    (workflow.PISettings(), "cstrctl.controllers:PIController.simc", ()),
    (workflow.SweepSettings(), "cstrctl.narx:hidden_size_sweep", ("hidden_sizes", "model")),
])
def test_settings_defaults_are_the_functions_defaults(settings, function, own):
    """The run's settings of a function mirror its keyword defaults: they cannot drift."""
    module, _, qualname = function.partition(":")
    target = importlib.import_module(module)
    for part in qualname.split("."):
        target = getattr(target, part)
    defaults = {name: p.default for name, p in inspect.signature(target).parameters.items()}
    for field in dataclasses.fields(settings):
        if field.name not in own:
            assert getattr(settings, field.name) == defaults[field.name], field.name


# ------------------------------------------------------------------ warnings
def _tests(verdict, failed=(), insufficient=(), n_samples=2500):
    """A stand-in for a CorrelationTestResult."""
    return types.SimpleNamespace(verdict=verdict, n_samples=n_samples, failed=tuple(failed),
                                 insufficient=tuple(insufficient))


def _loop(n_failed=0, n_unreachable=0, n_segments=4, limited=()):
    """A stand-in for a ClosedLoopResult with the given metrics and guard warnings."""
    metrics = types.SimpleNamespace(n_failed=n_failed, n_unreachable=n_unreachable,
                                    segments=(None,) * n_segments)
    return types.SimpleNamespace(metrics=lambda: metrics,
                                 metadata={"warnings": list(limited)})


def _result(config=None, *, verdicts=None, loops=None):
    verdicts = {"paper": _tests("passed"), "best": _tests("passed")} if verdicts is None \
        else verdicts
    loops = {"steps": {"nnmpc": _loop(), "pi": _loop()}} if loops is None else loops
    return workflow.RunResult(
        config=RunConfig() if config is None else config,
        identification={name: types.SimpleNamespace(correlation={"test": t, "training": None})
                        for name, t in verdicts.items()},
        closed_loop=loops)


@pytest.mark.parametrize("config", [RunConfig(), RunConfig().quick()])
def test_a_clean_tested_run_has_no_warnings(config):
    assert workflow.run_warnings(_result(config)) == []
    assert workflow.run_warnings(workflow.RunResult(config=config)) == []


@pytest.mark.parametrize("n_failed,n_unreachable,n_segments", [(3, 1, 4), (1, 2, 6)])
def test_warnings_say_what_went_wrong(n_failed, n_unreachable, n_segments):
    result = _result(
        verdicts={"paper": _tests("failed", failed=("ee", "ue"), insufficient=("ye_e2",),
                                  n_samples=1999),
                  "best": _tests("passed"),
                  "control": _tests("insufficient data", insufficient=("ee",), n_samples=80)},
        loops={"steps": {"nnmpc": _loop(n_failed, n_unreachable, n_segments),
                         "pi": _loop(0, n_unreachable, n_segments)},
               "regulation": {"nnmpc": _loop(), "lmpc": _loop(n_failed + 1)}})
    assert workflow.run_warnings(result) == [
        "model paper: correlation tests failed on the test record (ee, ue; N = 1999)",
        "model control: correlation tests have insufficient data on the test record "
        "(ee; N = 80)",
        f"closed loop steps/nnmpc: {n_failed} failed controller steps",
        f"scenario steps: {n_unreachable} of {n_segments} setpoints cannot be held by the "
        "run's plant (flagged, not scored)",
        f"closed loop regulation/lmpc: {n_failed + 1} failed controller steps"]


def test_warnings_name_the_setpoints_a_guard_limited():
    limited = ["setpoint 22.5 is above the reachable maximum 21.6 ...: limited to it",
               "setpoint 21 is above the reachable maximum 20.9 ...: limited to it"]
    result = _result(loops={"steps": {"nnmpc": _loop(limited=limited[:1]), "pi": _loop()},
                            "near-peak": {"lmpc": _loop(1, limited=limited[1:])}})
    assert workflow.run_warnings(result) == [
        f"closed loop steps/nnmpc: {limited[0]}",
        "closed loop near-peak/lmpc: 1 failed controller steps",
        f"closed loop near-peak/lmpc: {limited[1]}"]


def _check(model):
    """A SteadyStateCheck on three inputs where the plant's map rises twice."""
    return SteadyStateCheck(u=np.array([0.5, 1.0, 1.5]), plant=np.array([20.0, 21.0, 21.5]),
                            model=np.array(model, dtype=float))


def test_warnings_name_the_models_whose_steady_states_fail():
    result = _result()
    result.steady_states = {"paper": _check([22.0, 21.0, 21.4]),   # falls, then rises
                            "best": _check([20.3, 21.2, 21.6]),    # off, the right signs
                            "control": _check([20.0, np.nan, 21.5])}
    assert workflow.run_warnings(result) == [
        "model paper: its steady-state gain has the wrong sign on w1 in [0.50, 1.00] l/s "
        "(its steady states on held inputs against the plant's)",
        "model control: no stable steady state at 1 of 3 inputs (w1 1.00 to 1.00 l/s) "
        "(its steady states on held inputs against the plant's; none of its 4 fits "
        "passed, [models] control_fits)"]
    result.config = RunConfig().replace(models={"control_fits": 1})  # fitted once
    (line,) = [w for w in workflow.run_warnings(result) if w.startswith("model control")]
    assert line.endswith("(its steady states on held inputs against the plant's)")


@pytest.mark.parametrize("config", [RunConfig(), RunConfig().quick(),
                                    RunConfig().replace(plant={"k1": 1.1})])
def test_the_steady_state_check_spans_the_inputs_that_hold_the_lowest_setpoint(config):
    plant = CSTR(config.plant)
    grid = stages.operating_inputs(config, plant)
    lowest = min(float(np.min(sc.reference_signal()))
                 for sc in stages.make_scenarios(config, plant).values())
    assert grid.size == stages.N_STEADY_STATE_INPUTS and np.all(np.diff(grid) > 0)
    assert plant.steady_states(grid[0])[0].Cb == pytest.approx(lowest, abs=1e-9)
    # the map comes down to the lowest setpoint again only above the input bound, or at
    # the grid's end
    end = plant.steady_states(grid[-1])[0].Cb
    assert grid[-1] == plant.params.u_max or end == pytest.approx(lowest, abs=1e-9)
    inside = [plant.steady_states(w)[0].Cb for w in grid[1:-1]]
    assert min(inside) >= lowest - 1e-9


class _WarningController(OpenLoop):
    """An open loop that warns as a peak guard does on its 3rd step and with another
    warning on its 5th."""

    def step(self, y_measured, r, *, x=None):
        self._n = getattr(self, "_n", 0) + 1
        if self._n == 3:
            warnings.warn("setpoint 9 is above the reachable maximum 8: limited to it",
                          ReachabilityWarning, stacklevel=2)
        if self._n == 5:
            warnings.warn("something else", RuntimeWarning, stacklevel=2)
        return super().step(y_measured, r, x=x)


def test_a_closed_loop_of_the_run_keeps_its_guard_warnings_for_the_end():
    plant = CSTR()
    sc = Scenario.from_dict({"name": "two", "setpoints": [21.0, 21.2], "hold": 2.0})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = stages._closed_loop(plant, _WarningController, sc)
    assert res.metadata["warnings"] == [
        "setpoint 9 is above the reachable maximum 8: limited to it"]
    # the guard's warning is kept, not printed; any other warning still reaches the caller
    assert [(w.category, str(w.message)) for w in caught] == [
        (RuntimeWarning, "something else")]
    # the same loop outside the run: the plain closed loop warns as before
    with pytest.warns(ReachabilityWarning, match="limited to it"):
        run_closed_loop(plant, _WarningController(), sc)


@pytest.mark.parametrize("changes,expected", [
    ({"data": {"seed": 7}},
     ["data.seed = 7 was not tested; the README's figures are for data.seed = 0"]),
    ({"test_data": {"seed": 4}, "models": {"best": {"random_state": 2}}},
     ["test_data.seed = 4 was not tested; the README's figures are for test_data.seed = 1",
      "models.best.random_state = 2 was not tested; the README's figures are for "
      "models.best.random_state = 0"]),
    ({"plant": {"k1": 2.0}, "data": {"n_samples": 3000}},  # 3000 is --quick's
     ["settings outside the tested configurations (the defaults and --quick): "
      "plant.k1 = 2.0"]),
    ({"scenarios": {"duration": 25.0, "seed": 3}},
     ["scenarios.seed = 3 was not tested; the README's figures are for scenarios.seed = 0",
      "settings outside the tested configurations (the defaults and --quick): "
      "scenarios.duration = 25.0"]),
])
def test_config_outside_the_tested_range_warns(changes, expected):
    assert workflow.run_warnings(_result(RunConfig().replace(**changes))) == expected
    assert workflow.run_warnings(_result(RunConfig().quick().replace(**changes))) == expected


def test_cli_run_logs_each_stage_and_prints_the_warnings(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(workflow, "stage_nothing", lambda result, progress: None,
                        raising=False)
    monkeypatch.setattr(workflow, "STAGES", ("stage_nothing",))
    path = tmp_path / "run.toml"
    path.write_text("[data]\nseed = 5\n")
    out = tmp_path / "out"
    assert cli.main(["run", "--quick", "--config", str(path), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    assert "wrote" in captured.out and "warning" not in captured.out
    lines = captured.err.splitlines()
    assert [line.rsplit(" in ", 1)[0] for line in lines[:2]] == [
        "cstrctl run: nothing done", "cstrctl run: report done"]
    assert all(line.endswith(" s") for line in lines[:2])
    assert lines[2:] == ["warning: data.seed = 5 was not tested; the README's figures are "
                         "for data.seed = 0"]
    assert json.loads((out / "summary.json").read_text())["warnings"] == [lines[2][9:]]
    # the handler is the CLI's: removed again, the library adds none
    assert not logging.getLogger("cstrctl.workflow").handlers


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_warnings_read_real_correlation_tests(seed):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(400)
    drifting = correlation_tests(np.cumsum(rng.standard_normal(400)), u, y=u)
    short = correlation_tests(rng.standard_normal(200), u[:200], y=u[:200])
    assert drifting.verdict == "failed" and short.verdict == "insufficient data"
    warnings = workflow.run_warnings(_result(verdicts={"paper": drifting, "best": short}))
    assert warnings == [
        f"model paper: correlation tests failed on the test record "
        f"({', '.join(drifting.failed)}; N = 400)",
        f"model best: correlation tests have insufficient data on the test record "
        f"({', '.join(short.insufficient)}; N = 200)"]
    assert "ee" in drifting.failed


# ------------------------------------------------------------ mismatch scenarios
def test_default_run_has_two_mismatch_scenarios():
    config = RunConfig()
    assert config.scenarios.mismatch == ((("k1", 1.1),), (("Cb1", 0.9),))
    scs = stages.make_scenarios(config, CSTR(config.plant))
    assert list(scs) == [*config.scenarios.names, "mismatch k1 x1.1", "mismatch Cb1 x0.9"]
    for name, factors in (("mismatch k1 x1.1", {"k1": 1.1}), ("mismatch Cb1 x0.9",
                                                               {"Cb1": 0.9})):
        assert scs[name].mismatch == factors
        assert scs[name].n_samples * scs[name].dt == pytest.approx(5 * 100.0)
    quick = stages.make_scenarios(config.quick(), CSTR(config.plant))
    assert all(sc.n_samples * sc.dt == pytest.approx(40.0) for sc in quick.values())
    # the five named scenarios are what they always were
    for name in config.scenarios.names:
        assert scs[name] == scenario(name, seed=0, dt=0.2)


@pytest.mark.parametrize("toml", [
    '[scenarios]\nmismatch = [{k2 = 0.9}, {w2 = 1.2, Cb2 = 1.05}]\n',
    '[[scenarios.mismatch]]\nk2 = 0.9\n[[scenarios.mismatch]]\nCb2 = 1.05\nw2 = 1.2\n',
])
@pytest.mark.parametrize("plant", [{}, {"Cb1": 25.0}])
def test_toml_mismatch_reaches_the_scenarios(tmp_path, monkeypatch, toml, plant):
    path = tmp_path / "run.toml"
    path.write_text(toml + "[sweep]\nhidden_sizes = [3]\n" + _toml({"plant": plant}))
    config = load_config(path)
    assert config.scenarios.mismatch == ((("k2", 0.9),), (("Cb2", 1.05), ("w2", 1.2)))
    assert RunConfig.from_dict(config.to_dict()) == config
    assert config.to_dict()["scenarios"]["mismatch"] == [{"k2": 0.9},
                                                         {"Cb2": 1.05, "w2": 1.2}]
    rec = _Recorder(monkeypatch)
    result = workflow.execute(config.replace(scenarios={"names": ("steps",)}))
    names = [sc.name for _, _, sc in rec.loops[::len(CONTROLLERS)]]
    assert names == ["steps", "mismatch k2 x0.9", "mismatch Cb2 x1.05, w2 x1.2"]
    assert list(result.closed_loop) == names
    nominal = CSTRParams(**plant)
    for loop_plant, _, sc in rec.loops:
        assert loop_plant.params == nominal  # the controllers' plant stays nominal
        true = sc.true_plant(loop_plant).params
        for name in ("k1", "k2", "Cb1", "Cb2", "w2"):
            factor = sc.mismatch.get(name, 1.0)
            assert getattr(true, name) == pytest.approx(getattr(nominal, name) * factor)
        if sc.plant_mismatch:  # starts at rest on the true plant
            start = CSTR(true).steady_states(sc.u_prev)[0]
            assert sc.x0 == pytest.approx((start.h, start.Cb))
    # every controller was built on the nominal plant
    assert all(rec.controllers[n][0][0].params == nominal
               for n in ("LinearMPC", "IdealNMPC", "PIController.simc"))


def test_no_mismatch_scenarios():
    config = RunConfig.from_dict({"scenarios": {"mismatch": []}})
    assert config.scenarios.mismatch == ()
    assert list(stages.make_scenarios(config, CSTR())) == list(config.scenarios.names)


@pytest.mark.parametrize("factors", [{"k1": 1.1}, {"Cb1": 0.9}, {"w2": 1.2, "k2": 0.85}])
def test_summary_has_the_reachable_fields(factors):
    config = RunConfig()
    sc = mismatch_scenario(factors, hold=4.0)
    plant = CSTR(config.plant)
    runs = {"open-loop": run_closed_loop(plant, OpenLoop(dt=0.2, u_min=0.0, u_max=4.0), sc)}
    result = workflow.RunResult(config=config, closed_loop={sc.name: runs})
    entry = outputs.summary_dict(result)["closed_loop"][sc.name]["open-loop"]
    m = runs["open-loop"].metrics()
    assert set(REACHABLE_KEYS) <= set(entry)
    assert entry["n_unreachable"] == m.n_unreachable
    assert entry["n_unsettled_reachable"] == m.n_unsettled_reachable
    for key in ("max_abs_offset_reachable", "max_settling_time_reachable"):
        value = getattr(m, key)
        assert entry[key] == (value if math.isfinite(value) else None)
    json.dumps(entry, allow_nan=False)


def test_a_sweep_task_names_its_grid_point_as_the_sweep_point_takes_it():
    # the named fields are the function's parameters, so a task cannot pass them shifted
    assert stages._SweepPoint._fields == tuple(
        inspect.signature(stages._sweep_point).parameters)
    config = RunConfig.from_dict({"sweep": {"hidden_sizes": [3, 5],
                                            "lag_orders": [[2, 2], [3, 1]]}})
    tasks = stages._sweep_tasks(config, "train", "validation")
    assert [(t.args.lags, t.args.hidden) for t in tasks] == [
        ((2, 2), 3), ((2, 2), 5), ((3, 1), 3), ((3, 1), 5)]
    assert all(t.function is stages._sweep_point and t.args.train == "train"
               and t.args.k == config.sweep.k for t in tasks)
