"""Where the time of ``cstrctl run`` goes: wall and CPU seconds per stage and per part.

Runs :func:`cstrctl.workflow.run` (the full run and/or ``--quick``) into a temporary folder
with timers around every stage of :data:`cstrctl.workflow.STAGES`, around the report, and
around the parts inside the stages (each record, model fit, the sweep, each model's
validation, each controller's closed loops; the tasks that the stages run on worker
processes as the stages log them, and the parts of the report drawn on workers). CPU
seconds count this process and its child processes (worker processes included, via
psutil), so a stage run in parallel shows more CPU than wall time; a task's CPU is that
of its worker while it ran. Prints one table per run and the load average before and
after.

Run from the repository root::

    python benchmarks/bench_run.py            # the full run, then --quick
    python benchmarks/bench_run.py --quick    # only --quick
    python benchmarks/bench_run.py --full --json times.json --out /tmp/runs
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import logging
import os
import platform
import resource
import tempfile
import time

import matplotlib
import psutil

from cstrctl import __version__, workflow
from cstrctl.workflow import outputs, stages

#: Functions of cstrctl.workflow.stages timed as parts (when a stage calls them in this
#: process; the tasks of worker processes are timed by the stages themselves, in the
#: ``cstrctl.workflow`` log at DEBUG level).
_PARTS = ("make_record", "model_records", "fit_model", "run_sweep", "validate_model",
          "run_closed_loop")


class _Tasks(logging.Handler):
    """Collects the ``task NAME: WALL s, CPU s CPU`` lines of the stages."""

    def __init__(self, timer, order):
        super().__init__(logging.DEBUG)
        self.timer, self.order = timer, order

    def emit(self, record):
        if not record.msg.startswith("task "):
            return
        name, wall, cpu = record.args
        label = f"  task {name}"
        if label not in self.order:
            self.order.append(label)
        self.timer.wall[label] += wall
        self.timer.cpu[label] += cpu
        self.timer.calls[label] += 1


def cpu_seconds():
    """User + system CPU seconds of this process, its live children and reaped ones."""
    me = psutil.Process()
    total = sum(me.cpu_times()[:2])
    for child in me.children(recursive=True):
        try:
            total += sum(child.cpu_times()[:2])
        except psutil.Error:  # ended in between
            pass
    reaped = resource.getrusage(resource.RUSAGE_CHILDREN)
    return total + reaped.ru_utime + reaped.ru_stime


class Timer:
    """Wall and CPU seconds accumulated per label (with call counts)."""

    def __init__(self):
        self.wall = collections.defaultdict(float)
        self.cpu = collections.defaultdict(float)
        self.calls = collections.Counter()

    def wrap(self, label, function):
        @functools.wraps(function)
        def timed(*args, **kwargs):
            wall, cpu = time.perf_counter(), cpu_seconds()
            try:
                return function(*args, **kwargs)
            finally:
                self.wall[label] += time.perf_counter() - wall
                self.cpu[label] += cpu_seconds() - cpu
                self.calls[label] += 1
        return timed


def _label(name, args):
    """A part's label: the function and its model, record or controller."""
    if name in ("make_record", "fit_model", "model_records") and len(args) > 1:
        return f"  {name}({args[1]})"
    if name == "run_closed_loop" and len(args) > 1:
        return f"  run_closed_loop({type(args[1]).__name__})"
    return f"  {name}"


def timed_run(quick, out_dir=None):
    """One ``workflow.run`` with timers (into `out_dir`, or a temporary folder); returns
    (Timer, ordered labels, summary)."""
    timer = Timer()
    order = []
    saved = {}

    def install(module, name, label_of):
        original = getattr(module, name)
        saved[(module, name)] = original

        def wrapper(*args, **kwargs):
            label = label_of(args)
            if label not in order:
                order.append(label)
            return timer.wrap(label, original)(*args, **kwargs)
        setattr(module, name, wrapper)

    for stage in workflow.STAGES:
        install(workflow, stage, lambda args, s=stage: s.removeprefix("stage_"))
    for part in _PARTS:
        if hasattr(stages, part):
            install(stages, part, lambda args, p=part: _label(p, args))
    install(outputs, "build_report", lambda args: "report (build)")
    loggers = [logging.getLogger(name) for name in ("cstrctl.workflow", "cstrctl.reports")]
    handler, levels = _Tasks(timer, order), [logger.level for logger in loggers]
    for logger in loggers:
        logger.addHandler(handler)
        logger.setLevel(logging.DEBUG)
    wall, cpu = time.perf_counter(), cpu_seconds()
    try:
        if out_dir is not None:
            summary = workflow.run(out_dir=out_dir, quick=quick, progress=False)
        else:
            with tempfile.TemporaryDirectory() as folder:
                summary = workflow.run(out_dir=folder, quick=quick, progress=False)
    finally:
        for (module, name), original in saved.items():
            setattr(module, name, original)
        for logger, level in zip(loggers, levels, strict=True):
            logger.removeHandler(handler)
            logger.setLevel(level)
    timer.wall["total"] = time.perf_counter() - wall
    timer.cpu["total"] = cpu_seconds() - cpu
    staged = sum(timer.wall[s.removeprefix("stage_")] for s in workflow.STAGES)
    timer.wall["report (build + write)"] = timer.wall["total"] - staged
    timer.cpu["report (build + write)"] = timer.cpu["total"] - sum(
        timer.cpu[s.removeprefix("stage_")] for s in workflow.STAGES)
    parts = [label for label in order if label.startswith("  task report part")]
    order[:] = [label for label in order if label not in parts]  # under the report's line
    order += ["report (build + write)", *parts, "total"]
    return timer, order, summary


def print_table(title, timer, order):
    print(f"\n{title}")
    print(f"{'stage / part':<42}{'calls':>6}{'wall s':>9}{'CPU s':>9}")
    for label in order:
        if label == "report (build)":
            continue
        calls = timer.calls.get(label, "")
        print(f"{label:<42}{calls!s:>6}{timer.wall[label]:>9.1f}{timer.cpu[label]:>9.1f}")


def main(argv=None):
    matplotlib.use("Agg")  # as ``cstrctl run``: this process draws a share of the pages
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="only the --quick run")
    parser.add_argument("--full", action="store_true", help="only the full run")
    parser.add_argument("--json", help="also write the times to this file")
    parser.add_argument("--out", help="keep the outputs in OUT/full and OUT/quick")
    args = parser.parse_args(argv)
    runs = [q for q, wanted in ((False, not args.quick), (True, not args.full)) if wanted]
    print(f"cstrctl {__version__}, Python {platform.python_version()}, "
          f"{platform.machine()}, {os.cpu_count()} cores; load average "
          + " ".join(f"{x:.2f}" for x in os.getloadavg()))
    out = {}
    for quick in runs:
        name = "cstrctl run --quick" if quick else "cstrctl run"
        folder = None if args.out is None else os.path.join(
            args.out, "quick" if quick else "full")
        timer, order, _ = timed_run(quick, folder)
        print_table(f"{name}: load average after "
                    + " ".join(f"{x:.2f}" for x in os.getloadavg()), timer, order)
        out[name] = {label: {"wall_s": round(timer.wall[label], 2),
                             "cpu_s": round(timer.cpu[label], 2)} for label in order}
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
