"""Reference pieces shared by the validation benchmarks: a batched fixed-step RK4 of the
CSTR, the plant simulated with it for a batch of input records, and the regressor matrix
of a linear ARX model (run the scripts from the repository root,
``python benchmarks/bench_<name>.py``: the script's folder is then on ``sys.path``)."""

from __future__ import annotations

import numpy as np

from cstrctl.data import IdentificationConfig
from cstrctl.plant import CSTR

__all__ = ["DT", "X0", "arx_regressors", "rk4", "simulate_states"]

#: Sample time of the records (s): the identification data's.
DT = IdentificationConfig().dt
#: Start of every record: the plant's steady state at ``w1 = 1``, ``(h, Cb)``.
X0 = CSTR().steady_states(1.0)[0].x


def rk4(plant, x, u, h, substeps):
    """`substeps` classical RK4 steps of length `h` of ``plant.rhs`` with `u` held."""
    for _ in range(substeps):
        k1 = plant.rhs(0, x, u)
        k2 = plant.rhs(0, x + 0.5 * h * k1, u)
        k3 = plant.rhs(0, x + 0.5 * h * k2, u)
        k4 = plant.rhs(0, x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def simulate_states(U, substeps=4):
    """The CSTR for a batch of input records from :data:`X0`, fixed-step RK4 (``substeps``
    per sample of :data:`DT`; 1e-9 from ``CSTR.simulate``): states ``(n_rec, n, 2)``."""
    plant = CSTR()
    x = np.tile(X0, (U.shape[0], 1))
    X = np.empty((*U.shape, 2))
    h = DT / substeps
    for k in range(U.shape[1]):
        X[:, k] = x
        x = rk4(plant, x, U[:, k], h, substeps)
    return X


def arx_regressors(u, y, na=2, nb=2):
    """``(X, target, m)``: the ARX(na, nb) regressors with a constant, ``y[m:]``, ``m``."""
    m, n = max(na, nb), y.size
    X = np.column_stack([y[m - i:n - i] for i in range(1, na + 1)]
                        + [u[m - i:n - i] for i in range(1, nb + 1)] + [np.ones(n - m)])
    return X, y[m:], m
