"""The whole workflow behind ``cstrctl run``: configuration, stages and their outputs.

A run generates identification data on the simulated CSTR, fits the NARX models (the
paper's 4-7-1 structure, the best recipe and the NNMPC's control model) and sweeps the
hidden size, validates every model (one-step, k-step and free-run errors, Billings and
Voon correlation tests), runs every controller (NNMPC, linearised MPC, PI, ideal NMPC and
the open loop) on every scenario, and writes ``report.pdf``, ``summary.json`` and the
figures as PNG files into one folder (``docs/design.md``, section 2).

- :mod:`~cstrctl.workflow.config`: :class:`RunConfig`, composed of the library's own
  configuration objects, and its TOML file (:func:`load_config`);
- :mod:`~cstrctl.workflow.settings`: the settings the library has no class for;
- :mod:`~cstrctl.workflow.stages`: the stages and the factories they share with the CLI;
- :mod:`~cstrctl.workflow.result`: :class:`RunResult`;
- :mod:`~cstrctl.workflow.outputs`: :func:`execute`, :func:`run` and ``summary.json``.

The stages are looked up here when a run starts (tests replace them on this module).
"""

from cstrctl.workflow._toml import ConfigError, read_toml
from cstrctl.workflow.config import SECTIONS, RunConfig, load_config
from cstrctl.workflow.outputs import (
    build_report,
    execute,
    git_commit,
    run,
    run_metadata,
    run_warnings,
    summary_dict,
)
from cstrctl.workflow.result import RunResult
from cstrctl.workflow.settings import (
    Models,
    NARXParams,
    PISettings,
    ScenarioSettings,
    SweepSettings,
    ValidationSettings,
)
from cstrctl.workflow.stages import (
    STAGES,
    control_records,
    fit_model,
    make_controllers,
    make_record,
    make_scenarios,
    model_records,
    noisy_test_record,
    run_sweep,
    stage_closed_loop,
    stage_data,
    stage_identification,
    stage_validation,
)

__all__ = [
    "SECTIONS",
    "STAGES",
    "ConfigError",
    "Models",
    "NARXParams",
    "PISettings",
    "RunConfig",
    "RunResult",
    "ScenarioSettings",
    "SweepSettings",
    "ValidationSettings",
    "build_report",
    "control_records",
    "execute",
    "fit_model",
    "git_commit",
    "load_config",
    "make_controllers",
    "make_record",
    "make_scenarios",
    "model_records",
    "noisy_test_record",
    "read_toml",
    "run",
    "run_metadata",
    "run_sweep",
    "run_warnings",
    "stage_closed_loop",
    "stage_data",
    "stage_identification",
    "stage_validation",
    "summary_dict",
]
