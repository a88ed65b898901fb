"""Running the stages and writing a run: ``summary.json``, ``report.pdf`` and the figures.

:func:`execute` runs every stage of :data:`~cstrctl.workflow.STAGES` and returns the
:class:`~cstrctl.workflow.RunResult`; :func:`run` also writes it, atomically: the files are
built in a temporary folder and moved into place only when every stage has succeeded.
"""

from __future__ import annotations

import json
import logging
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from importlib.metadata import PackageNotFoundError, version

from cstrctl import reports
from cstrctl._validate import int_seed
from cstrctl.plant import OUTFLOW_COEFF
from cstrctl.workflow.config import RunConfig
from cstrctl.workflow.result import RunResult
from cstrctl.workflow.stages import N_WORKERS, _n_units, _Progress

__all__ = ["build_report", "execute", "git_commit", "run", "run_metadata", "run_warnings",
           "summary_dict"]

#: One INFO record per finished stage ("identification done in 41.2 s"); the library
#: adds no handler (``cstrctl run`` shows them on a stderr that is not a terminal).
_log = logging.getLogger("cstrctl.workflow")


# ----------------------------------------------------------------------- metadata
def run_metadata():
    """Versions of the packages a run depends on, the Python version and the git commit.

    Returns
    -------
    dict
        ``{"versions": {package: version}, "git_commit": str or None, "platform": str}``.
    """
    versions = {"python": platform.python_version()}
    for name in ("cstrctl", "numpy", "scipy", "control", "scikit-learn", "cvxpy", "osqp",
                 "matplotlib", "tqdm"):
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = "not installed"
    return {"versions": versions, "git_commit": git_commit(), "platform": platform.platform()}


def git_commit():
    """The commit of the cstrctl source tree (``+dirty`` with local changes), or None.

    Returns
    -------
    str or None
    """
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=5,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "") if commit else None


# ------------------------------------------------------------------------ summary
def _finite(value):
    """JSON-safe float: NaN and inf become None."""
    value = float(value)
    return value if math.isfinite(value) else None


def _structure(model):
    """The structure of a NARX model as a dict (lags, hidden units, training loss, network
    inputs, and the input history it sees in seconds)."""
    return {"n_output_lags": int(model.n_output_lags), "n_input_lags": int(model.n_input_lags),
            "input_delay": int(model.input_delay),
            "n_hidden": int(model.hidden_layer_size), "loss": str(model.loss),
            "dt": float(model.dt_), "n_inputs": int(model.n_network_inputs),
            "input_memory": float(model.n_input_history_ * model.dt_)}


def _billings(key, tests):
    """``{key: {TEST: {...}}, key_passed: bool}`` of one record's correlation tests."""
    return {key: {t.name: {"n_outside": t.n_outside, "n_lags": t.n_counted,
                           "threshold": t.threshold, "p_value": _finite(t.p_value),
                           "passed": bool(t.passed),
                           "verdict": reports.correlation_verdict(t),
                           "n_samples": reports.correlation_n_samples(t, tests)}
                  for t in tests},
            f"{key}_passed": bool(tests.passed)}


# ----------------------------------------------------------------------- warnings
#: The leaves of the configuration that are seeds (their warning names the README's).
_SEED_KEYS = ("seed", "random_state")


def _flat(tree, prefix=""):
    """``{"a.b.c": value}`` of nested dicts."""
    out = {}
    for key, value in tree.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _config_warnings(config):
    """Seeds that differ from the defaults, and settings that neither the defaults nor
    ``--quick`` (the tested configurations, the README's figures) use."""
    out = []
    default = RunConfig().seeds()
    for key, value in config.seeds().items():
        # the noisy test record's seed is test_data.seed's: warned about there
        if key in default and not key.startswith("noisy") and value != default[key]:
            out.append(f"{key} = {value} was not tested; the README's figures are for "
                       f"{key} = {default[key]}")
    quick = _flat(RunConfig().quick()._changes())
    untested = [f"{key} = {value!r}" for key, value in _flat(config._changes()).items()
                if key.rsplit(".", 1)[-1] not in _SEED_KEYS
                and (key not in quick or quick[key] != value)]
    if untested:
        out.append("settings outside the tested configurations (the defaults and "
                   "--quick): " + ", ".join(untested))
    return out


def run_warnings(result):
    """What went wrong in a run, one sentence each, from the run's own numbers.

    Failed controller steps and setpoints a controller's peak guard limited (per scenario
    and controller), models whose correlation tests fail or have too few samples on the
    test record, models whose steady states have the wrong gain sign or none stable in
    the control region (``RunResult.steady_states``), scenarios with setpoints the run's
    plant cannot hold, and seeds or settings outside the tested configurations (the
    defaults and :meth:`RunConfig.quick`, the configurations of the README's figures).

    Parameters
    ----------
    result : RunResult
        A run's result (:func:`execute`).

    Returns
    -------
    list of str
        Empty when nothing went wrong.
    """
    out = []
    for name, val in result.identification.items():
        tests = val.correlation["test"]
        if tests.verdict == "failed":
            out.append(f"model {name}: correlation tests failed on the test record ("
                       f"{', '.join(tests.failed)}; N = {tests.n_samples})")
        elif tests.verdict == "insufficient data":
            out.append(f"model {name}: correlation tests have insufficient data on the test "
                       f"record ({', '.join(tests.insufficient)}; "
                       f"N = {tests.n_samples})")
    n_fits = result.config.models.control_fits
    for name, check in result.steady_states.items():
        tried = (f"; none of its {n_fits} fits passed, [models] control_fits"
                 if name == "control" and n_fits > 1 else "")
        for problem in check.problems():
            out.append(f"model {name}: {problem} (its steady states on held inputs "
                       f"against the plant's{tried})")
    for scenario, runs in result.closed_loop.items():
        metrics = {controller: res.metrics() for controller, res in runs.items()}
        for controller, m in metrics.items():
            if m.n_failed:
                out.append(f"closed loop {scenario}/{controller}: {m.n_failed} failed "
                           "controller steps")
            out.extend(f"closed loop {scenario}/{controller}: {message}"
                       for message in runs[controller].metadata.get("warnings", ()))
        # reachability is the true plant's: the same for every controller of a scenario
        unreachable = max((m.n_unreachable for m in metrics.values()), default=0)
        if unreachable:
            n_segments = max(len(m.segments) for m in metrics.values())
            out.append(f"scenario {scenario}: {unreachable} of {n_segments} setpoints "
                       "cannot be held by the run's plant (flagged, not scored)")
    return out + _config_warnings(result.config)


def _scenarios(result):
    """Per scenario: its description, noise, plant mismatch and setpoints (with whether the
    simulated plant can hold each), read from its first run."""
    out = {}
    for name, runs in result.closed_loop.items():
        res = next(iter(runs.values()))
        info = res.metadata.get("scenario", {})
        segments = res.metrics().segments
        out[name] = {"description": str(info.get("description", "")),
                     "noise_std": float(info.get("noise_std") or 0.0),
                     "plant_mismatch": dict(info.get("plant_mismatch") or {}),
                     "setpoints": [float(seg.setpoint) for seg in segments],
                     "reachable": [bool(seg.reachable) for seg in segments]}
    return out


def _plant(result):
    """The peak of the steady-state map and the level's time constant at the linear MPC's
    operating input, ``2 (w1 + w2) / c^2`` for ``dh/dt = w1 + w2 - c sqrt(h)``."""
    out = {}
    if result.steady_state_map is not None:
        peak = result.steady_state_map.peak
        out.update(peak_w1=float(peak.w1), peak_Cb=float(peak.Cb))
    w = result.config.lmpc.operating_input + result.config.plant.w2
    out["level_time_constant"] = float(2.0 * w / OUTFLOW_COEFF ** 2)
    return out


def summary_dict(result):
    """The ``summary.json`` content of a run (identification and closed-loop metrics).

    Parameters
    ----------
    result : RunResult
        A run's result (:func:`execute`).

    Returns
    -------
    dict
        Keys::

            {"identification": {STRUCTURE: {"nrmse_one_step_test", "nrmse_k_step_test",
                "nrmse_free_run_test", ..., "billings": {TEST: {"n_outside", "n_lags",
                "passed", "verdict", "n_samples"}}, "billings_training": ...,
                "billings_noisy_test": ..., "nrmse_one_step_noisy_test", ...,
                "steady_state": {"u_min", "u_max", "n_inputs", "max_abs_error",
                "n_missing", "wrong_sign", "verdict"}}},
             "closed_loop": {SCENARIO: {CONTROLLER: {"iae", "ise", "tv_u", "max_overshoot",
                "u_min", "u_max", "failed_steps", "solve_ms_median", "solve_ms_p95",
                "max_abs_offset_reachable", "iae_reachable", "n_unreachable",
                "n_unsettled_reachable",
                "max_settling_time_reachable", ...}}},
             "scenarios": {SCENARIO: {"description", "noise_std", "plant_mismatch",
                "setpoints", "reachable"}},
             "plant": {"peak_w1", "peak_Cb", "level_time_constant"},
             "hidden_size_sweep": ..., "config": ..., "metadata": ...,
             "warnings": [str, ...]}

        ``verdict`` is ``'passed'``, ``'failed'`` or ``'insufficient data'`` and
        ``n_samples`` the residual samples it rests on. ``billings_noisy_test`` and the
        ``*_noisy_test`` errors are those on the test record with measurement noise of
        ``noise_std_noisy_test`` (``config.validation.noise_std``; absent when it is 0).
        ``max_overshoot`` is the largest overshoot in percent of the setpoint step over
        the ``n_steps`` segments whose step exceeds the settling band, 0 when there is
        none (a pure regulation scenario). Undefined values (a settling time that never
        came) are ``null``. The ``*_reachable`` fields and ``n_unreachable`` count only
        the setpoints the true plant can hold (``Scenario.reachable``; a mismatch scenario
        has unreachable ones, docs/design.md section 3). ``warnings`` is
        :func:`run_warnings`.
    """
    ident = {}
    for name, val in result.identification.items():
        model = result.models[name]
        entry = {"structure": _structure(model),
                 # the seed of its initial weights (the control model: of the fit kept;
                 # with n_init > 1 of its first initialisation); None if not an int
                 "random_state": int_seed(model.random_state)}
        for part, record in (("train", "training"), ("validation", "validation"),
                             ("test", "test")):
            for kind in ("one_step", "k_step", "free_run"):
                stats = val.statistics(record, kind)
                entry[f"nrmse_{kind}_{part}"] = _finite(stats.nrmse)
                entry[f"fit_percent_{kind}_{part}"] = _finite(stats.fit_percent)
        entry["k_step"] = val.k
        for key, record in (("billings", "test"), ("billings_training", "training")):
            entry.update(_billings(key, val.correlation[record]))
        noisy = result.identification_noisy.get(name)
        if noisy is not None:
            entry["noise_std_noisy_test"] = float(result.config.validation.noise_std)
            for kind in ("one_step", "k_step", "free_run"):
                entry[f"nrmse_{kind}_noisy_test"] = _finite(
                    noisy.statistics("test_noisy", kind).nrmse)
            entry.update(_billings("billings_noisy_test", noisy.correlation["test_noisy"]))
        if name in result.steady_states:
            entry["steady_state"] = result.steady_states[name].to_dict()
        ident[name] = entry
    closed = {}
    for name, runs in result.closed_loop.items():
        closed[name] = {}
        for controller, res in runs.items():
            m = res.metrics()
            closed[name][controller] = {
                "label": res.controller, "iae": _finite(m.iae), "ise": _finite(m.ise),
                "itae": _finite(m.itae), "tv_u": _finite(m.tv_u),
                # percent of the step; a scenario without setpoint steps has none: 0
                "max_overshoot": float(m.max_overshoot) if math.isfinite(m.max_overshoot)
                else 0.0,
                "n_steps": sum(math.isfinite(seg.overshoot) for seg in m.segments),
                "max_settling_time": _finite(m.max_settling_time),
                "max_abs_offset": _finite(m.max_abs_offset),
                "max_abs_offset_reachable": _finite(m.max_abs_offset_reachable),
                "iae_reachable": _finite(m.iae_reachable),
                "n_unreachable": int(m.n_unreachable),
                "n_unsettled_reachable": int(m.n_unsettled_reachable),
                "max_settling_time_reachable": _finite(m.max_settling_time_reachable),
                "time_on_bound": _finite(m.time_on_bound),
                "u_min": _finite(m.u_min), "u_max": _finite(m.u_max),
                "failed_steps": int(m.n_failed),
                "solve_ms_median": _finite(m.solve_ms_median),
                "solve_ms_p95": _finite(m.solve_ms_p95)}
    out = {"identification": ident, "closed_loop": closed, "scenarios": _scenarios(result),
           "plant": _plant(result)}
    if result.sweep is not None:
        out["hidden_size_sweep"] = result.sweep.to_dict()
    out["config"] = result.config.to_dict()
    out["metadata"] = result.metadata
    out["warnings"] = run_warnings(result)
    return out


def build_report(result, summary=None):
    """The pages of ``report.pdf`` from a run result, its findings first.

    Parameters
    ----------
    result : RunResult
    summary : dict, optional
        The run's :func:`summary_dict`, computed when omitted; the findings page is drawn
        from it (:func:`cstrctl.reports.findings`).

    Returns
    -------
    cstrctl.reports.Report
    """
    return reports.run_report(result, summary_dict(result) if summary is None else summary)


# ------------------------------------------------------------------------ running
#: Folder of the fitted models inside a run's output folder.
_MODELS_DIR = "models"


def _write_models(models, folder):
    """Save every fitted model as ``_MODELS_DIR/NAME.npz`` under `folder`.

    Returns ``{name: "models/NAME.npz"}`` (paths relative to `folder`, ``/``-separated
    as in ``summary.json``).
    """
    if not models:
        return {}
    os.makedirs(os.path.join(folder, _MODELS_DIR), exist_ok=True)
    out = {}
    for name, model in models.items():
        relative = f"{_MODELS_DIR}/{name}.npz"
        model.save(os.path.join(folder, *relative.split("/")))
        out[name] = relative
    return out


def _check_config(config):
    config = RunConfig() if config is None else config
    if not isinstance(config, RunConfig):
        raise TypeError(f"`config` must be a RunConfig; got {type(config).__name__}.")
    return config


def _run_stages(result, bar):
    """Every stage of ``cstrctl.workflow.STAGES`` in order, timed into ``result.metadata``.

    The stages are looked up on the ``cstrctl.workflow`` package when the run starts, so
    a test can replace one there (or the tuple of names).
    """
    package = sys.modules[__package__]
    timings = result.metadata.setdefault("timings_s", {})
    for stage in package.STAGES:
        start = time.perf_counter()
        getattr(package, stage)(result, bar)
        name = stage.removeprefix("stage_")
        timings[name] = round(time.perf_counter() - start, 3)
        _log.info("%s done in %.1f s", name, timings[name])


def execute(config=None, *, progress=False):
    """Run every stage and return the :class:`RunResult`, writing nothing.

    Parameters
    ----------
    config : RunConfig, optional
        Defaults when omitted.
    progress : bool, default=False
        Show a progress bar.

    Returns
    -------
    RunResult

    Raises
    ------
    TypeError
        If `config` is not a RunConfig.
    """
    config = _check_config(config)
    result = RunResult(config=config, metadata=run_metadata())
    bar = _Progress(_n_units(config), bool(progress))
    try:
        _run_stages(result, bar)
    finally:
        bar.close()
    return result


def run(config=None, out_dir="reports", *, quick=False, progress=None):
    """Run the whole workflow and write ``report.pdf``, ``summary.json`` and PNG figures.

    Parameters
    ----------
    config : RunConfig, optional
        Defaults when omitted.
    out_dir : str or os.PathLike, default='reports'
        Output folder, created if missing. Files are built in a temporary folder inside it
        and moved into place one by one (``os.replace``) only after every stage succeeded,
        ``report.pdf`` last: an interrupted run leaves no half-written report. Every
        fitted model is written as ``models/NAME.npz`` (:meth:`NARXModel.save
        <cstrctl.narx.NARXModel.save>`; ``NARXModel.load`` reads it back).
    quick : bool, default=False
        Use :meth:`RunConfig.quick` (smaller data, shorter scenarios).
    progress : bool, optional
        Show a progress bar on stderr; default: only when stderr is a terminal.

    Returns
    -------
    dict
        The summary (as written to ``summary.json``, whose ``"models"`` maps each model's
        name to its file relative to `out_dir`, e.g. ``{"paper": "models/paper.npz"}``)
        with ``"files"`` (every file written, paths under `out_dir`) added.

    Raises
    ------
    TypeError
        If `config` is not a RunConfig.
    """
    config = _check_config(config)
    if quick:
        config = config.quick()
    if progress is None:
        progress = sys.stderr.isatty()
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    result = RunResult(config=config, metadata={**run_metadata(), "quick": bool(quick)})
    timings = result.metadata.setdefault("timings_s", {})
    bar = _Progress(_n_units(config), bool(progress))
    tmp = tempfile.mkdtemp(prefix=".cstrctl-run-", dir=out_dir)
    try:
        _run_stages(result, bar)
        bar.stage("report")
        start = time.perf_counter()
        summary = summary_dict(result)
        report = build_report(result, summary)
        written = report.write(tmp, metadata={"Subject": "cstrctl run"}, n_workers=N_WORKERS)
        timings["report"] = round(time.perf_counter() - start, 3)
        _log.info("report done in %.1f s", timings["report"])
        models = _write_models(result.models, tmp)
        summary["models"] = models
        summary["report"] = {"n_pages": written["n_pages"], "pages": report.names}
        with open(os.path.join(tmp, "summary.json"), "w") as fh:
            json.dump(summary, fh, indent=2, allow_nan=False)
        bar.advance()
        files = [os.path.basename(p) for p in written["pngs"]] + list(models.values()) \
            + ["summary.json", "report.pdf"]
        if models:
            os.makedirs(os.path.join(out_dir, _MODELS_DIR), exist_ok=True)
        for name in files:
            os.replace(os.path.join(tmp, name), os.path.join(out_dir, name))
    finally:
        bar.close()
        shutil.rmtree(tmp, ignore_errors=True)
    summary["files"] = [os.path.join(out_dir, name) for name in files]
    return summary
