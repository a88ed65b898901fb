"""Linear MPC baseline: the plant linearised at one operating point, solved by OSQP.

The cost, horizons and bounds are those of the NNMPC (see :class:`MPCConfig`). The QP is
set up in OSQP once, and each sample only its linear term and bounds change before OSQP
re-solves with a warm start (:mod:`cstrctl.controllers._lmpc_qp`; its cvxpy formulation is
kept as the reference path, ``qp_interface='cvxpy'``). A
steady-state Kalman filter (:class:`~cstrctl.controllers.estimators.DisturbanceKalmanFilter`)
estimates the state and a constant output disturbance from the Cb measurement alone, which
makes the controller offset-free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cstrctl._constants import QP_INTERFACES
from cstrctl._validate import as_float_array, check_finite_positive, check_int
from cstrctl.controllers._cost import HorizonCost
from cstrctl.controllers._lmpc_qp import CvxpyProblem, OSQPProblem
from cstrctl.controllers._reachable import plant_peak_guard
from cstrctl.controllers._receding import MPCSolution, RecedingHorizonMixin
from cstrctl.controllers.base import Controller
from cstrctl.controllers.config import MAX_ITER, MPCConfig
from cstrctl.controllers.estimators import DisturbanceKalmanFilter
from cstrctl.plant import CSTR

__all__ = ["LinearMPC", "LinearMPCConfig"]


@dataclass(frozen=True, kw_only=True)
class LinearMPCConfig(MPCConfig):
    """Settings of :class:`LinearMPC` (the fields of :class:`MPCConfig` plus these).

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
        The setpoint kept this far below the reachable maximum the controller estimates
        (its nominal model's peak plus the offset of the plant from that model simulated
        beside it), as in :class:`~cstrctl.controllers.NNMPCConfig`, and the input at or
        below the model's peak input while it is limited. Gated by the loop's own data
        (:class:`~cstrctl.controllers._reachable.PeakEvidence`): it engages only once the
        output has stalled below the setpoint while the input pushed up, until the
        setpoint changes. So a mismatch that raises the peak above the estimate (additive,
        it under-estimates such a peak: ungated, Cb1 x1.1 held a reachable setpoint 0.1
        below the true peak 0.08 short of it) leaves the offset-free tracking of a
        reachable setpoint untouched, while an unreachable one no longer drives the loop
        onto the falling branch (the trap of ``bench_robustness.py``).
        None turns the guard off.
    operating_input : float, default=1.0
        Input ``w1`` of the steady state the plant is linearised at (the upper branch
        where there are several).
    state_noise : float, default=1e-4
        Process-noise variance of each plant state in the Kalman filter.
    disturbance_noise : float, default=1e-2
        Variance of the random-walk output disturbance; larger tracks model error faster.
    measurement_noise : float, default=1e-3
        Variance of the Cb measurement noise.
    eps_abs, eps_rel : float, default=1e-6
        OSQP tolerances.
    max_iter : int, default=10000
        OSQP iteration limit, at most :data:`~cstrctl.controllers.config.MAX_ITER`.
    qp_interface : {'osqp', 'cvxpy'}, default='osqp'
        How the QP reaches OSQP (:data:`~cstrctl._constants.QP_INTERFACES`): set up in
        OSQP directly once, each step updating only its linear term and bounds (about
        0.03 ms a solve on ``steps``, ``benchmarks/bench_lmpc.py``), or through its cvxpy
        formulation, the readable reference, which re-applies the parameters through
        cvxpy's canonicalisation each step (about 1.3 ms). Both solve the same QP to the
        same tolerances, unpolished; their plans agree to those tolerances.
    """

    peak_margin: float | None = 0.05
    operating_input: float = 1.0
    state_noise: float = 1e-4
    disturbance_noise: float = 1e-2
    measurement_noise: float = 1e-3
    eps_abs: float = 1e-6
    eps_rel: float = 1e-6
    max_iter: int = 10000
    qp_interface: str = "osqp"

    def __post_init__(self):
        super().__post_init__()
        if self.peak_margin is not None:
            check_finite_positive("peak_margin", self.peak_margin, allow_zero=True)
        check_finite_positive("operating_input", self.operating_input, allow_zero=True)
        for name in ("state_noise", "disturbance_noise", "measurement_noise", "eps_abs",
                     "eps_rel"):
            check_finite_positive(name, getattr(self, name))
        check_int("max_iter", self.max_iter, minimum=1, maximum=MAX_ITER)
        if self.qp_interface not in QP_INTERFACES:
            raise ValueError(f"`qp_interface` must be one of {QP_INTERFACES}; got "
                             f"{self.qp_interface!r}.")


class LinearMPC(RecedingHorizonMixin, Controller):
    """MPC on the ZOH-discretised linearisation of the plant, with a Kalman filter.

    Parameters
    ----------
    plant : CSTR, optional
        The plant to linearise; the default CSTR if omitted.
    config : LinearMPCConfig, optional
        Horizons, weights, bounds, operating point, filter and solver settings.

    Attributes
    ----------
    x_op : ndarray, shape (2,)
        Operating state ``[h, Cb]``.
    u_op : float
        Operating input.
    A, B, C : ndarray
        Discrete model of the deviations: ``dx+ = A dx + B du``, ``dy = C dx``.
    gain : ndarray, shape (3,)
        Kalman filter gain on the innovation, for ``[dh, dCb, d]``.
    problem : cvxpy.Problem or None
        The parametrized problem (built once) with ``qp_interface='cvxpy'``, else None.

    Notes
    -----
    With ``dx`` the state deviation and ``d`` the output disturbance, the predictions are
    ``yhat(k+i) = Cb_op + d + C A^i dx + sum_j C A^(i-1-j) B (u(k+j) - u_op)``, affine in the
    free moves: a quadratic program in ``Nu`` variables whose parameters are the reference
    minus the free response, and the last input. The filter runs on the model augmented
    with ``d(k+1) = d(k)``; its gain comes from the discrete Riccati equation
    (``control.dlqe``) and is applied in the filtered ("current estimate") form
    ``P C^T (C P C^T + R)^-1``.

    Examples
    --------
    >>> ctrl = LinearMPC()
    >>> ctrl.reset(y0=21.4764, u0=1.0)
    >>> u = ctrl.step(21.4764, 20.0)
    >>> 0.0 <= u < 1.0
    True
    """

    name = "linear MPC"

    def __init__(self, plant=None, config=None):
        plant = CSTR() if plant is None else plant
        if not isinstance(plant, CSTR):
            raise TypeError(f"`plant` must be a CSTR; got {type(plant).__name__}.")
        config = LinearMPCConfig() if config is None else config
        if not isinstance(config, LinearMPCConfig):
            raise TypeError(f"`config` must be a LinearMPCConfig; got "
                            f"{type(config).__name__}.")
        super().__init__(dt=config.dt, u_min=config.u_min, u_max=config.u_max,
                         strict=config.strict)
        self.plant = plant
        self.config = config
        c = config
        op = plant.steady_states(c.operating_input)[0]
        self.x_op = op.x
        self.u_op = float(c.operating_input)
        self.y_op = float(op.Cb)
        sysd = plant.linearize_discrete(op.x, self.u_op, c.dt)
        A, B, C = (np.asarray(m, dtype=float) for m in (sysd.A, sysd.B, sysd.C))
        self.A, self.B, self.C = A, B[:, 0], C[0]

        # prediction matrices over the horizon
        n2 = c.N2
        Phi = np.empty((n2, 2))
        impulse = np.empty(n2)
        Ai = np.eye(2)
        for i in range(n2):
            impulse[i] = self.C @ Ai @ self.B          # C A^i B
            Ai = A @ Ai
            Phi[i] = self.C @ Ai                        # C A^(i+1)
        Gam = np.zeros((n2, n2))
        for i in range(n2):
            Gam[i, :i + 1] = impulse[i::-1]
        self._Phi = Phi
        self._Gam = Gam
        self._cost = cost = HorizonCost(c)
        G = (Gam @ cost.M)[cost.sel]
        self._G = G
        self._free_const = -self.u_op * Gam.sum(axis=1)   # inputs at zero deviation

        # Kalman filter on [dx; d]
        self._filter = DisturbanceKalmanFilter(
            A, self.B, self.C, u_op=self.u_op, y_op=self.y_op, state_noise=c.state_noise,
            disturbance_noise=c.disturbance_noise, measurement_noise=c.measurement_noise)

        # the QP, set up once: each step only its target and last input change
        qp_class = OSQPProblem if c.qp_interface == "osqp" else CvxpyProblem
        self._qp = qp_class(G, cost.D, cost.e1, c)
        self._plan = None
        # the peak guard on the nominal plant's map, gated by the loop's evidence, its
        # offset from the nominal plant simulated on the applied inputs
        self._guard, self._evidence, self._offset = plant_peak_guard(
            plant, c.peak_margin, c.dt, c.u_max)
        if c.qp_interface == "cvxpy":
            # the first solve compiles the parameter map (tens of ms): now, not in a step
            self._solve(self._filter.dx, 0.0, self.y_op, self.u_op, warm=None)

    def __repr__(self):
        return f"LinearMPC(config={self.config!r})"

    @property
    def problem(self):
        """The cvxpy problem of the reference path (``qp_interface='cvxpy'``), else None."""
        return getattr(self._qp, "problem", None)

    @property
    def gain(self):
        """The Kalman filter gain on the innovation, for ``[dh, dCb, d]``."""
        return self._filter.gain

    @property
    def state_estimate(self):
        """The filtered state estimate ``[h, Cb]`` (absolute)."""
        return self.x_op + self._filter.dx

    @property
    def disturbance_estimate(self):
        """The estimated output disturbance ``d``."""
        return self._filter.d

    def _reset(self, y0, u0, x0):
        # start at the model's steady state for u0, the disturbance explaining y0
        self._filter.reset(y0, u0)
        self._plan = None
        self._preview = None
        self._reset_guard(u0)

    def plan(self, x, u_prev, r, d=0.0):
        """Solve the QP from the state `x` with output disturbance `d` (filter untouched).

        Parameters
        ----------
        x : array_like, shape (2,)
            State estimate ``[h, Cb]`` (absolute).
        u_prev : float
            The last applied input.
        r : float or array_like, shape (N2,)
            Setpoint (held) or its preview ``r(k+1), ..., r(k+N2)``.
        d : float, default=0.0
            Output disturbance.

        Returns
        -------
        MPCSolution
        """
        x = as_float_array("x", x, shape=(2,))
        return self._solve(x - self.x_op, float(d), r, float(u_prev), warm=None)

    def _solve(self, dx, d, r, u_prev, warm):
        cost = self._cost
        free_full = self.y_op + d + self._Phi @ dx + self._free_const
        result = self._qp.solve(cost.reference(r) - free_full[cost.sel], u_prev, warm)
        if not result.solved:
            return MPCSolution(u=np.full(self.config.Nu, np.nan), y=np.full(self.config.N2,
                               np.nan), cost=float("nan"), success=False, status=1,
                               message=f"OSQP status: {result.status}",
                               iterations=result.iterations)
        # OSQP meets the bounds to its tolerance only
        v = np.clip(result.v, self.config.u_min, self.config.u_max)
        y = free_full + self._Gam @ (cost.M @ v)
        return MPCSolution(u=v, y=y, cost=result.cost, success=True, status=0,
                           message=result.status, iterations=result.iterations)

    def _compute(self, y_measured, r, x):
        kf = self._filter
        kf.correct(y_measured)
        warm = None
        if self._plan is not None:
            warm = np.concatenate([self._plan[1:], self._plan[-1:]])
        r = self._take_reference(r)
        if self._guard is not None:
            r = self._limit_reference(r, self._offset.offset(y_measured), y=y_measured)
        solution = self._solve(kf.dx, kf.d, r, self.u_last, warm)
        if solution.success and self._u_cap is not None:
            solution.u = np.minimum(solution.u, max(self._u_cap, self.config.u_min))
        self._u_cap = None
        info = self._info(solution)
        if solution.success:
            self._plan = solution.u
            return float(solution.u[0]), info
        return None, info

    def _commit(self, u):
        self._filter.predict(u)
        self._commit_guard(u)
