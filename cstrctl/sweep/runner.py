"""Running a sweep: check it, fit the models once, run the cases on an engine, keep the rows.

:func:`run` is ``cstrctl sweep``: it checks the whole spec (:func:`~cstrctl.sweep.design`)
before any work, refuses a folder that holds another sweep, fits each distinct NNMPC
model once (one task each; cached in ``DIR/models/KEY.npz`` by a hash of what determines
it, read back on later runs), runs the cases not done yet, writes every row as it comes
(:class:`~cstrctl.sweep.store.ResultStore`) and, at the end, the report. Progress: a bar
with ETA on a terminal (tqdm; Dask's own bar on a cluster), log lines (logger
``cstrctl.sweep``) otherwise.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from dataclasses import dataclass, field

from tqdm.auto import tqdm

from cstrctl import __version__
from cstrctl._validate import check_int
from cstrctl.data import atomic_write
from cstrctl.narx import NARXModel
from cstrctl.sweep.design import design
from cstrctl.sweep.engines import EngineFailure, LokyEngine, Shared
from cstrctl.sweep.report import summary_rows, write_report
from cstrctl.sweep.spec import SweepSpec, load_spec
from cstrctl.sweep.store import ResultStore
from cstrctl.sweep.tasks import METRIC_DTYPES, failed_row, fit_or_error, run_case

__all__ = ["SweepResult", "run"]

_log = logging.getLogger("cstrctl.sweep")
#: Seconds between two progress log lines (when stderr is not a terminal).
LOG_INTERVAL = 30.0


@dataclass
class SweepResult:
    """What a sweep left in its folder.

    Attributes
    ----------
    table : pandas.DataFrame
        One row per finished case (``DIR/results.parquet``), sorted by ``case``.
    folder : str
        The sweep's folder.
    files : list of str
        Files written: the table, ``sweep.json``, the report and its PNGs.
    n_cases : int
        Cases of the design.
    n_run : int
        Cases run by this call (the others were done before, or beyond ``limit``).
    engine : str
        The engine, as it describes itself.
    timings : dict
        Seconds spent: ``setup``, ``models``, ``cases``, ``report``, ``total``.
    """

    table: object
    folder: str
    files: list = field(default_factory=list)
    n_cases: int = 0
    n_run: int = 0
    engine: str = ""
    timings: dict = field(default_factory=dict)

    @property
    def cases_per_second(self):
        """Cases run by this call per second of the case phase (NaN if none ran)."""
        seconds = self.timings.get("cases", 0.0)
        return self.n_run / seconds if self.n_run and seconds > 0 else float("nan")

    def summary(self):
        """Per controller: cases, errors, IAE and TV(u) (median, 95th percentile, worst).

        Returns
        -------
        str
        """
        header, rows = summary_rows(self.table)
        widths = [max(len(str(h)), *(len(_cell(r[i])) for r in rows)) if rows else len(h)
                  for i, h in enumerate(header)]
        lines = ["  ".join(f"{h:>{w}}" for h, w in zip(header, widths, strict=True))]
        lines += ["  ".join(f"{_cell(v):>{w}}" for v, w in zip(r, widths, strict=True))
                  for r in rows]
        done = len(self.table)
        lines.append(f"{done} of {self.n_cases} cases done ({self.n_run} run now, "
                     f"{self.engine}, {self.timings.get('cases', 0.0):.1f} s of cases, "
                     f"{self.cases_per_second:.2f} cases/s)")
        return "\n".join(lines)


def _cell(value):
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


class _Progress:
    """A tqdm bar (with ETA), log lines, or nothing."""

    def __init__(self, total, mode):
        self.total, self.mode, self.n, self.errors = total, mode, 0, 0
        self.start = self._last = time.monotonic()
        self._bar = tqdm(total=total, desc="cstrctl sweep", unit="case",
                         dynamic_ncols=True) if mode == "bar" else None

    def update(self, row):
        self.n += 1
        self.errors += row["status"] != "ok"
        if self._bar is not None:
            self._bar.update()
            if self.errors:
                self._bar.set_postfix(errors=self.errors, refresh=False)
        elif self.mode == "log":
            now = time.monotonic()
            if now - self._last >= LOG_INTERVAL or self.n == self.total:
                self._last = now
                rate = self.n / max(now - self.start, 1e-9)
                eta = (self.total - self.n) / rate
                _log.info("%d/%d cases, %d not ok, %.2f cases/s, ETA %.0f s", self.n,
                          self.total, self.errors, rate, eta)

    def close(self):
        if self._bar is not None:
            self._bar.close()


def _write_json(path, data):
    with atomic_write(path, "w") as fh:
        json.dump(data, fh, indent=2, allow_nan=False)


def _claim(folder, spec, n_cases, resume):
    """Check the folder is this sweep's (or new), write ``sweep.json``; return its dict."""
    path = os.path.join(folder, "sweep.json")
    digest = spec.digest()
    if os.path.exists(path):
        with open(path) as fh:
            info = json.load(fh)
        if info.get("digest") != digest:
            raise ValueError(f"`out_dir` {folder!r} holds another sweep (spec digest "
                             f"{info.get('digest')}, this spec's {digest}): choose another "
                             f"folder.")
        if not resume:
            raise ValueError(f"`out_dir` {folder!r} holds this sweep already: pass "
                             f"resume=True (--resume) to run the missing cases, or choose "
                             f"another folder.")
        return info
    if os.path.exists(os.path.join(folder, "results.parquet")):
        raise ValueError(f"`out_dir` {folder!r} has a results.parquet but no sweep.json: "
                         f"choose another folder.")
    info = {"digest": digest, "name": spec.name, "source": spec.source, "n_cases": n_cases,
            "cstrctl": __version__, "spec": spec.to_dict(), "runs": []}
    _write_json(path, info)
    return info


def _models(design_, todo, folder, engine, progress):
    """``{key: (key, bytes)}`` of the models the cases to run need; errors by key."""
    keys = sorted({c["model"] for c in todo if c["model"]})
    os.makedirs(os.path.join(folder, "models"), exist_ok=True)
    found, errors, to_fit = {}, {}, []
    for key in keys:
        path = os.path.join(folder, "models", f"{key}.npz")
        if os.path.exists(path):
            NARXModel.load(path)  # a damaged file is an error here, not in every case
            with open(path, "rb") as fh:
                found[key] = (key, fh.read())
        else:
            to_fit.append(key)
    if to_fit:
        _log.info("fitting %d model(s) of the NNMPC (one task each)", len(to_fit))
        tasks = [(design_.model_config_json(key),) for key in to_fit]
        for i, (data, error) in engine.map_unordered(fit_or_error, tasks, prefix="fit",
                                                     progress=progress):
            key = to_fit[i]
            if error is not None:
                errors[key] = error
                continue
            with atomic_write(os.path.join(folder, "models", f"{key}.npz")) as fh:
                fh.write(data)
            found[key] = (key, data)
    return found, errors


def _progress_mode(progress):
    if progress is None:
        return "bar" if sys.stderr.isatty() else "log"
    return "bar" if progress else "log"


def run(spec, out_dir, *, engine=None, resume=False, limit=None, progress=None,
        report=True):
    """Run a sweep into `out_dir`: ``results.parquet``, ``sweep.json``, the report.

    Parameters
    ----------
    spec : SweepSpec or str or os.PathLike
        The spec, or its TOML file.
    out_dir : str or os.PathLike
        The sweep's folder, created if missing; it must be new, or hold this same sweep
        when `resume` is set.
    engine : LokyEngine or DaskEngine, optional
        Where the tasks run; default joblib's loky on every core.
    resume : bool, default=False
        Run only the cases missing from `out_dir` (and those the engine lost before).
    limit : int, optional
        Only the first `limit` cases of the design (a slice; ``resume`` completes it).
    progress : bool, optional
        A bar on stderr (True) or log lines (False); default: a bar on a terminal.
    report : bool, default=True
        Write ``sweep.pdf`` and its PNG files.

    Returns
    -------
    SweepResult

    Raises
    ------
    ConfigError
        If the spec has a bad key or value (before any work).
    ValueError
        If `out_dir` holds another sweep, or this one without `resume`, or `limit` is
        not a positive integer.
    """
    start = time.perf_counter()
    spec = spec if isinstance(spec, SweepSpec) else load_spec(spec)
    if limit is not None:
        limit = check_int("limit", limit, minimum=1)
    design_ = design(spec)  # every value checked before any work
    engine = LokyEngine() if engine is None else engine
    folder = os.fspath(out_dir)
    os.makedirs(folder, exist_ok=True)
    info = _claim(folder, spec, design_.n_cases, resume)
    store = ResultStore(folder, {**design_.dtypes, **METRIC_DTYPES})
    selected = design_.cases[:limit]
    changes = design_.case_changes[:limit]
    done = store.done() if resume else set()
    todo = [(c, j) for c, j in zip(selected, changes, strict=True) if c["case_id"] not in done]
    mode = _progress_mode(progress)
    timings = {}
    with engine:
        timings["setup"] = time.perf_counter() - start
        _log.info("sweep %r: %d cases, %d to run (%s)", spec.name, design_.n_cases,
                  len(todo), engine.describe())
        t0 = time.perf_counter()
        models, model_errors = _models(design_, [c for c, _ in todo], folder, engine,
                                       mode == "bar" and engine.draws_progress)
        timings["models"] = time.perf_counter() - t0
        described = engine.describe()
        t0 = time.perf_counter()
        n_run = _run_cases(todo, design_.base_json, models, model_errors, engine, store,
                           mode)
        timings["cases"] = time.perf_counter() - t0
    table = store.read()
    files = [store.path, os.path.join(folder, "sweep.json")]
    t0 = time.perf_counter()
    if report and len(table):
        files += write_report(table, design_, folder)
    timings["report"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - start
    info["runs"].append({"engine": described, "n_run": n_run, "limit": limit,
                         "resume": bool(resume),
                         "timings_s": {k: round(v, 3) for k, v in timings.items()}})
    _write_json(os.path.join(folder, "sweep.json"), info)
    return SweepResult(table=table, folder=folder, files=files, n_cases=design_.n_cases,
                       n_run=n_run, engine=described, timings=timings)


def _run_cases(todo, base_json, models, model_errors, engine, store, mode):
    """Run the cases on the engine, every row into the store; return how many ran."""
    tasks, cases, n_run = [], [], 0
    shared = {**models, "base": base_json}  # sent to each Dask worker once
    bar = _Progress(len(todo), mode if not (mode == "bar" and engine.draws_progress)
                    else None)
    try:
        for case, changes in todo:
            key = case["model"]
            if key in model_errors:  # its model could not be fitted: recorded, not run
                row = failed_row(case, "error", f"fitting the NNMPC's model failed: "
                                                f"{model_errors[key]}")
                store.add(row)
                bar.update(row)
                n_run += 1
                continue
            tasks.append((case, Shared("base"), changes, Shared(key) if key else None))
            cases.append(case)
        results = engine.map_unordered(run_case, tasks, shared=shared, prefix="case",
                                       progress=mode == "bar" and engine.draws_progress)
        for i, row in results:
            if isinstance(row, EngineFailure):
                row = failed_row(cases[i], "lost", row.message)
            store.add(row)
            bar.update(row)
            n_run += 1
    finally:
        bar.close()
        store.compact()  # also on Ctrl-C: every finished case is kept
    return n_run
