"""Fixtures shared by several test files."""

import subprocess
import sys
import warnings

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
