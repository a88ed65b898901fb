"""Fixtures shared by several test files."""

import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from cstrctl import narx


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory):
    """One ``cstrctl run --quick`` per session: its output folder and the finished process
    (the slow tests of the workflow, the saved models and the CLI read it)."""
    out = tmp_path_factory.mktemp("quick")
    done = subprocess.run([sys.executable, "-m", "cstrctl.cli", "run", "--quick", "--out",
                           str(out)], capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr
    return out, done


@pytest.fixture(scope="session")
def control_model():
    """The NNMPC's default control model (``narx.fit_control_model``), fitted once per
    session with one BLAS thread, as ``cstrctl run`` fits it (its weights depend on the
    round-off of threaded sums)."""
    with warnings.catch_warnings(), threadpool_limits(1):
        warnings.simplefilter("ignore")
        return narx.fit_control_model(random_state=0)


@pytest.fixture(scope="session")
def tank_like_record():
    """``record(seed, n_holds) -> (u, y)``: a small record of a tank-like plant (a level
    filling from the input, an output that follows it), the input held 10 samples at a
    time, for NARX models with tank filters that fit in about a second."""
    def record(seed, n_holds):
        rng = np.random.default_rng(seed)
        u = np.repeat(rng.uniform(0.0, 4.0, n_holds), 10)
        y = np.zeros(u.size)
        h = 30.0
        for t in range(1, u.size):
            h = max(h + 0.2 * (u[t - 1] + 0.1 - 0.2 * math.sqrt(h)), 1.0)
            y[t] = 0.8 * y[t - 1] + 0.2 * (20.0 + math.tanh(u[t - 1] - 0.2 * math.sqrt(h)))
        return u, y

    return record
