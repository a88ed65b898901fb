"""Tasks on this process and loky workers (cstrctl/_parallel.py): the results of a loop.

Against the plain loop: the results in the tasks' order for several orders and process
counts, the parent and a worker both taking tasks, one process running the tasks here in
the given order, the first error raised (from the parent or from a worker) with no
task started after it, and joblib.Parallel working before and after in the same process.
"""

from __future__ import annotations

import os
import time

import pytest
from joblib import Parallel, delayed

from cstrctl._parallel import run_tasks


def _square_and_pid(x, pause=0.0):
    time.sleep(pause)
    return x * x, os.getpid()


def _fail_on(x, bad):
    if x == bad:
        raise ValueError(f"task {x} failed on purpose")
    return x


@pytest.mark.parametrize("n_processes, order", [
    (2, None), (2, [5, 3, 1, 0, 2, 4]), (3, [0, 5, 1, 4, 2, 3]), (2, [5, 4, 3, 2, 1, 0])])
def test_results_keep_the_order_of_the_tasks(n_processes, order):
    tasks = [(_square_and_pid, (i, 0.05)) for i in range(6)]
    out = run_tasks(tasks, n_processes, order=order)
    assert [value for value, _ in out] == [i * i for i in range(6)]
    pids = {pid for _, pid in out}
    assert os.getpid() in pids and len(pids) >= 2  # this process and a worker worked


def test_without_here_only_workers_take_tasks():
    out = run_tasks([(_square_and_pid, (i, 0.02)) for i in range(4)], 2, here=False)
    assert [value for value, _ in out] == [0, 1, 4, 9]
    assert os.getpid() not in {pid for _, pid in out}


@pytest.mark.parametrize("n_processes", [1, 5])
def test_one_process_or_one_task_runs_here_in_order(n_processes):
    calls = []
    tasks = [(calls.append, (i,)) for i in range(3)]
    if n_processes == 1:
        assert run_tasks(tasks, 1, order=[2, 0, 1]) == [None] * 3
        assert calls == [2, 0, 1]
    else:
        assert run_tasks(tasks[:1], n_processes) == [None]
        assert calls == [0]


@pytest.mark.parametrize("bad", [0, 3, 7])
def test_the_first_error_is_raised(bad):
    tasks = [(_fail_on, (i, bad)) for i in range(8)]
    with pytest.raises(ValueError, match=f"task {bad} failed on purpose"):
        run_tasks(tasks, 2)


def test_no_task_starts_after_an_error_here():
    calls = []

    def record(i):  # runs here only (a local function; the error is this process's)
        calls.append(i)
        if i == 1:
            raise RuntimeError("stop")

    with pytest.raises(RuntimeError, match="stop"):
        run_tasks([(record, (i,)) for i in range(5)], 1)
    assert calls == [0, 1]


def test_joblib_parallel_runs_before_and_after():
    # the workers are joblib's: a joblib.Parallel in the same process reuses or replaces
    # them (a bare loky executor broke the next Parallel's temporary-folder manager)
    tasks = [(_square_and_pid, (i, 0.01)) for i in range(4)]
    assert [v for v, _ in run_tasks(tasks, 2)] == [0, 1, 4, 9]
    for n_jobs in (2, 1, 2):
        out = Parallel(n_jobs=n_jobs, backend="loky")(delayed(abs)(-i) for i in range(4))
        assert out == [0, 1, 2, 3]
        assert [v for v, _ in run_tasks(tasks, 2)] == [0, 1, 4, 9]


#: A fresh parent process, as `cstrctl run` is one, with Python's SIGINT handler (a test
#: suite started in the background inherits SIGINT ignored). argv: the case (here,
#: process, thread) and the folder the tasks write to.
_INTERRUPT_SCRIPT = """
import os, signal, sys, threading, time
from pathlib import Path
from cstrctl._parallel import run_tasks

case, folder = sys.argv[1], Path(sys.argv[2])
parent = os.getpid()
# Ctrl-C as a terminal's process meets it: a process started in the background by a
# shell without job control (CI's scripts) inherits SIGINT ignored, and Python then
# installs no KeyboardInterrupt handler
signal.signal(signal.SIGINT, signal.default_int_handler)

def task(i):
    if os.getpid() == parent:
        raise KeyboardInterrupt          # Ctrl-C in the parent's own task
    (folder / "started").mkdir(exist_ok=True)
    time.sleep(3.0)
    (folder / str(i)).write_text("done")

def interrupt_once_a_task_runs():
    while not (folder / "started").exists():
        time.sleep(0.01)
    if case == "process":                # the kernel picks the thread
        os.kill(parent, signal.SIGINT)
    else:                                # delivered to this thread, not the main one
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)

if case != "here":
    threading.Thread(target=interrupt_once_a_task_runs, daemon=True).start()
try:
    run_tasks([(task, (i,)) for i in range(6)], 2, here=case == "here")
except KeyboardInterrupt:
    time.sleep(4.0)   # a task in flight would have finished by now, had it not been killed
    print("interrupted", sorted(p.name for p in folder.iterdir()))
else:
    print("not interrupted")
"""


@pytest.mark.parametrize("case", ["here", "process", "thread"])
def test_an_interrupt_stops_the_workers_at_once(tmp_path, case):
    # the parent's own task is interrupted (here), or the parent is interrupted while it
    # waits (SIGINT once a worker runs a task, to the process or to another thread)
    import subprocess
    import sys

    script = tmp_path / "interrupt.py"
    script.write_text(_INTERRUPT_SCRIPT)
    folder = tmp_path / "tasks"
    folder.mkdir()
    out = subprocess.run([sys.executable, str(script), case, str(folder)], check=True,
                         capture_output=True, text=True, timeout=120).stdout
    assert out.split("\n")[-2] in ("interrupted []", "interrupted ['started']"), out


@pytest.mark.parametrize(("n_processes", "order", "match"), [
    (0, None, "n_processes"), (2, [0, 0, 1], "order"), (2, [0, 1], "order"),
    (2, [0, 1, 3], "order")])
def test_bad_arguments_are_refused_before_any_task(n_processes, order, match):
    calls = []
    with pytest.raises(ValueError, match=match):
        run_tasks([(calls.append, (i,)) for i in range(3)], n_processes, order=order)
    assert calls == []
