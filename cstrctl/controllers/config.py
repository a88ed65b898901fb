"""The settings every model-predictive controller shares, and the bounds that keep it runnable.

:class:`MPCConfig` holds the horizons, weights and bounds of the cost of docs/design.md
section 2.4; each controller's own configuration (:class:`~cstrctl.controllers.NNMPCConfig`,
:class:`~cstrctl.controllers.LinearMPCConfig`, :class:`~cstrctl.controllers.NMPCConfig`)
extends it with its model and solver settings.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from cstrctl._validate import check_finite_positive, check_int

__all__ = ["MAX_HORIZON", "MAX_ITER", "MPCConfig"]

#: Largest horizon ``N1``, ``N2`` or ``Nu``: the predictions and their Jacobian are
#: ``N2 x N2`` per model evaluation, so longer horizons cannot run in reasonable time.
MAX_HORIZON = 1000

#: Largest iteration (or evaluation) limit of an MPC's solver, per sample.
MAX_ITER = 100_000


@dataclass(frozen=True, kw_only=True)
class MPCConfig:
    """Horizons, weights and bounds shared by every model-predictive controller.

    Parameters
    ----------
    N1 : int, default=1
        First predicted sample in the tracking term (``minimum_horizon``).
    N2 : int, default=7
        Last predicted sample in the tracking term (``prediction_horizon``), at most
        :data:`MAX_HORIZON`.
    Nu : int, default=2
        Number of free moves (``control_horizon``); the input is held after ``Nu``.
    rho : float, default=0.05
        Weight of the squared input moves ``du``.
    u_min, u_max : float, default=0.0, 4.0
        Input bounds (l/s).
    du_max : float, optional
        Limit on each move ``|u(k+j) - u(k+j-1)|``; none by default.
    dt : float, default=0.2
        Sample time (s).
    strict : bool, default=False
        Raise :class:`~cstrctl.controllers.ControllerError` on a failed step instead of
        applying the fallback input.

    Raises
    ------
    ValueError
        If ``N1 < 1``, ``N2 < N1``, ``Nu < 1``, ``Nu > N2``, a horizon exceeds
        :data:`MAX_HORIZON`, ``rho < 0``, the bounds are not ``u_min < u_max``,
        ``du_max <= 0`` or ``dt <= 0``.
    TypeError
        If a horizon is not an integer or `strict` not a bool.
    """

    N1: int = 1
    N2: int = 7
    Nu: int = 2
    rho: float = 0.05
    u_min: float = 0.0
    u_max: float = 4.0
    du_max: float | None = None
    dt: float = 0.2
    strict: bool = False

    def __post_init__(self):
        check_int("N1", self.N1, minimum=1, maximum=MAX_HORIZON)
        check_int("N2", self.N2, minimum=1, maximum=MAX_HORIZON)
        check_int("Nu", self.Nu, minimum=1, maximum=MAX_HORIZON)
        if self.N2 < self.N1:
            raise ValueError(f"`N2` must be >= `N1`; got N1={self.N1}, N2={self.N2}.")
        if self.Nu > self.N2:
            raise ValueError(f"`Nu` must be <= `N2`; got Nu={self.Nu}, N2={self.N2}.")
        check_finite_positive("rho", self.rho, allow_zero=True)
        for name in ("u_min", "u_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                    or not np.isfinite(value):
                raise ValueError(f"`{name}` must be a finite number; got {value!r}.")
        if not self.u_min < self.u_max:
            raise ValueError("input bounds must satisfy u_min < u_max; "
                             f"got u_min={self.u_min}, u_max={self.u_max}.")
        if self.du_max is not None:
            check_finite_positive("du_max", self.du_max)
        check_finite_positive("dt", self.dt)
        if not isinstance(self.strict, bool):
            raise TypeError(f"`strict` must be a bool; got {type(self.strict).__name__}.")
