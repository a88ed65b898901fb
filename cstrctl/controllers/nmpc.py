"""Ideal nonlinear MPC: the cost of the NNMPC with the true plant equations as the model.

It reads the full plant state, so it is not deployable from the Cb measurement alone; it is
the best any model-based controller with these horizons can do, and the yardstick for the
others.
"""

from __future__ import annotations

from dataclasses import dataclass

from cstrctl._constants import DEFAULT_METHOD, METHODS
from cstrctl._validate import as_float_array, check_finite_positive, check_int
from cstrctl.controllers._reachable import plant_peak_guard
from cstrctl.controllers._receding import PredictiveController
from cstrctl.controllers._rk4 import rk4_horizon
from cstrctl.controllers.config import MAX_ITER, MPCConfig
from cstrctl.plant import CSTR

__all__ = ["IdealNMPC", "NMPCConfig", "rk4_horizon"]

#: Most RK4 steps per sample of the prediction model (each costs a model evaluation).
MAX_SUBSTEPS = 1000


@dataclass(frozen=True, kw_only=True)
class NMPCConfig(MPCConfig):
    """Settings of :class:`IdealNMPC` (the fields of :class:`MPCConfig` plus these).

    Parameters
    ----------
    N1, N2, Nu : int, default=1, 7, 2
        Horizons, as in :class:`~cstrctl.controllers.MPCConfig`.
    rho, u_min, u_max, du_max, dt : float, default=0.05, 0.0, 4.0, None, 0.2
        Move weight, input bounds, move limit and sample time, as in
        :class:`~cstrctl.controllers.MPCConfig`.
    strict : bool, default=False
        Raise on a failed step instead of applying the fallback input.
    peak_margin : float or None, default=0.05
        The setpoint kept this far below the reachable maximum the controller estimates,
        gated by the loop's own evidence of being at or past the peak: the guard of
        :class:`~cstrctl.controllers.LinearMPCConfig` (``peak_margin``), on the nominal
        plant's map. None turns the guard off.
    method : str, default='gauss-newton'
        One of ``'L-BFGS-B'``, ``'SLSQP'``, ``'trf'``, ``'gauss-newton'``, ``'matlab'``
        (see :class:`~cstrctl.controllers.NNMPC`).
    substeps : int, default=4
        Classical Runge-Kutta steps per sample in the prediction model, at most
        :data:`MAX_SUBSTEPS`.
    max_iter : int, default=100
        Iteration limit of the solver, at most :data:`~cstrctl.controllers.config.MAX_ITER`.
    tol : float, default=1e-7
        Tolerance on the moves (and its square on the cost).
    """

    peak_margin: float | None = 0.05
    method: str = DEFAULT_METHOD
    substeps: int = 4
    max_iter: int = 100
    tol: float = 1e-7

    def __post_init__(self):
        super().__post_init__()
        if self.peak_margin is not None:
            check_finite_positive("peak_margin", self.peak_margin, allow_zero=True)
        if self.method not in METHODS:
            raise ValueError(f"`method` must be one of {METHODS}; got {self.method!r}.")
        check_int("substeps", self.substeps, minimum=1, maximum=MAX_SUBSTEPS)
        check_int("max_iter", self.max_iter, minimum=1, maximum=MAX_ITER)
        check_finite_positive("tol", self.tol)


class IdealNMPC(PredictiveController):
    """Nonlinear MPC with the true plant as its prediction model (full-state feedback).

    Minimises the cost of docs/design.md section 2.4 (see :class:`MPCConfig`) with predictions
    from RK4 integration of the plant equations (``substeps`` steps per sample) and their
    exact derivative, warm-started from the shifted last plan.

    Parameters
    ----------
    plant : CSTR, optional
        The plant (its parameters are the prediction model); the default CSTR if omitted.
    config : NMPCConfig, optional
        Horizons, weights, bounds and solver settings; defaults if omitted.

    Examples
    --------
    >>> from cstrctl import CSTR
    >>> ctrl = IdealNMPC(CSTR())
    >>> ctrl.reset(y0=21.4764, u0=1.0, x0=[30.25, 21.4764])
    >>> u = ctrl.step(21.4764, 20.0, x=[30.25, 21.4764])
    >>> u < 1.0
    True
    """

    uses_state = True
    name = "ideal NMPC"

    def __init__(self, plant=None, config=None):
        plant = CSTR() if plant is None else plant
        if not isinstance(plant, CSTR):
            raise TypeError(f"`plant` must be a CSTR; got {type(plant).__name__}.")
        config = NMPCConfig() if config is None else config
        if not isinstance(config, NMPCConfig):
            raise TypeError(f"`config` must be an NMPCConfig; got {type(config).__name__}.")
        super().__init__(config, config.method, max_iter=config.max_iter, tol=config.tol)
        self.plant = plant
        self._x = None
        # its model's steady-state map, offset by the measurement's distance from its
        # model simulated in parallel on the applied inputs
        self._guard, self._evidence, self._offset = plant_peak_guard(
            plant, config.peak_margin, config.dt, config.u_max)

    def __repr__(self):
        return f"IdealNMPC(config={self.config!r})"

    def _reset(self, y0, u0, x0):
        self._x = as_float_array("x0", x0, shape=(2,))
        self._plan = None
        self._preview = None
        self._reset_guard(u0)

    def _predict(self, u_full):
        return rk4_horizon(self.plant, self._x, u_full, self.config.dt, self.config.substeps)

    def plan(self, x, u_prev, r):
        """Solve the receding-horizon problem from the state `x` (no side effects on the plan).

        Parameters
        ----------
        x : array_like, shape (2,)
            Plant state ``[h, Cb]``.
        u_prev : float
            The last applied input ``u(k-1)``.
        r : float or array_like, shape (N2,)
            Setpoint (held) or its preview ``r(k+1), ..., r(k+N2)``.

        Returns
        -------
        MPCSolution
        """
        self._x = as_float_array("x", x, shape=(2,))
        saved = self._plan
        self._plan = None
        try:
            return self._solve(r, float(u_prev))
        finally:
            self._plan = saved

    def _compute(self, y_measured, r, x):
        self._x = x
        r = self._take_reference(r)
        if self._guard is not None:
            r = self._limit_reference(r, self._offset.offset(y_measured), y=y_measured)
        solution = self._solve(r, self.u_last)
        self._u_cap = None
        self._plan = solution.u if solution.success else self._plan
        return float(solution.u[0]), self._info(solution)

    def _commit(self, u):
        self._commit_guard(u)
