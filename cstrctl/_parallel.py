"""Independent tasks on this process and worker processes (loky), the results in order.

Why this process works too: a worker process costs its start and its imports (about 3 CPU
seconds for cstrctl, scikit-learn, SciPy, matplotlib and numba's cached kernels), while
the parent that waits for it has all of that loaded already. So ``n_processes`` counts the
parent: two processes are the parent and one loky worker. The tasks are taken in the
given order by whichever process is free (the parent from its own loop, each worker
through a feeder thread that keeps one task in flight), so the longest-first order of
the callers still packs the work.
"""

from __future__ import annotations

import collections
import threading

from cstrctl._validate import check_int

__all__ = ["run_tasks"]

#: Environment of the worker processes: one BLAS/OpenMP thread, as joblib gives each of
#: two workers on two cores (the tasks limit BLAS to one thread themselves).
_WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def run_tasks(tasks, n_processes, order=None, *, here=True):
    """``[function(*args) for function, args in tasks]`` on this process and workers.

    Parameters
    ----------
    tasks : list of tuple
        ``(function, args)``; on a worker both are pickled (cloudpickle), so they must be
        picklable.
    n_processes : int
        Processes taking tasks, this one included (unless `here` is False): 1 runs every
        task here, in `order`; ``n`` adds ``n - 1`` loky workers (reused from call to
        call).
    order : sequence of int, optional
        The order in which the tasks are taken (each index once); ``range(len(tasks))``
        by default.
    here : bool, default=True
        Whether this process takes tasks too; False: ``n_processes`` workers take them
        all (this process only waits).

    Returns
    -------
    list
        The results, in the order of `tasks`.

    Raises
    ------
    Exception
        The exception a task raised (this process's first, else the first a worker's
        task raised), once the tasks already started have finished; no further task is
        started after it.
    KeyboardInterrupt
        At once: an interrupt (Ctrl-C) in this process, while it runs a task or waits,
        stops the workers (their tasks in flight are killed) and starts no further task.
    ValueError
        If `n_processes` is not a positive integer or `order` is not an order of the tasks.
    """
    check_int("n_processes", n_processes, minimum=1)
    if order is not None and sorted(order) != list(range(len(tasks))):
        raise ValueError(f"`order` must hold each index of the {len(tasks)} tasks once; "
                         f"got {list(order)!r}.")
    queue = collections.deque(range(len(tasks)) if order is None else order)
    results = [None] * len(tasks)
    n_workers = min(n_processes, len(queue)) - here
    if n_workers < 1:
        for i in queue:
            function, args = tasks[i]
            results[i] = function(*args)
        return results
    # joblib's (loky) only when there are workers; its own factory, so that a later
    # joblib.Parallel in this process can reuse or replace the executor
    from joblib.executor import get_memmapping_executor

    # max_nbytes=None: arguments pickled whole, no memory-mapped files left behind
    executor = get_memmapping_executor(n_workers, env=_WORKER_ENV, max_nbytes=None)
    lock, errors = threading.Lock(), []

    def take():
        with lock:
            return queue.popleft() if queue and not errors else None

    def feed():  # one task at a time on one worker
        while (i := take()) is not None:
            function, args = tasks[i]
            try:
                results[i] = executor.submit(function, *args).result()
            except BaseException as exc:  # re-raised by the parent
                with lock:
                    errors.append(exc)

    feeders = [threading.Thread(target=feed, daemon=True) for _ in range(n_workers)]
    for thread in feeders:
        thread.start()
    try:
        while here and (i := take()) is not None:
            function, args = tasks[i]
            results[i] = function(*args)
        for thread in feeders:  # in short waits: a Ctrl-C that the kernel handed to
            while thread.is_alive():  # another thread is seen by this one at once
                thread.join(0.05)
    except BaseException as exc:
        with lock:
            errors.insert(0, exc)
        if not isinstance(exc, Exception):  # Ctrl-C or exit: the workers' tasks killed
            executor.shutdown(wait=False, kill_workers=True)
            raise
        for thread in feeders:  # a task's error: the tasks in flight finish
            thread.join()
    if errors:
        raise errors[0]
    return results
