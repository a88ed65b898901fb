"""Keep BLAS to one thread where the package works on small matrices.

An MPC's solve (SciPy's L-BFGS-B calls LAPACK on tiny matrices) and a NARX fit (the
Levenberg-Marquardt normal equations of a few hundred weights) are faster on one thread,
and a fit gives the same weights on every machine: a threaded BLAS sum rounds differently
with the thread count, and the control model's training amplifies that round-off.
"""

from __future__ import annotations

import functools

from threadpoolctl import ThreadpoolController

__all__ = ["single_threaded_blas"]


@functools.cache
def _threadpools():
    # created on first use, so that it sees the BLAS libraries loaded by then
    return ThreadpoolController()


def single_threaded_blas():
    """A context limiting BLAS to one thread (threadpoolctl, a scikit-learn dependency).

    SciPy's L-BFGS-B calls LAPACK on its tiny matrices; a multi-threaded OpenBLAS on a busy
    machine then spends milliseconds synchronising threads per call (measured: 24 ms
    instead of 0.4 ms per solve on two loaded cores). Limiting costs about 20 us.

    Returns
    -------
    threadpoolctl context manager
        Restores the previous limits on exit.
    """
    return _threadpools().limit(limits=1, user_api="blas")
