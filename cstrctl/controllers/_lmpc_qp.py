"""The quadratic program of the linear MPC, posed for OSQP directly or through cvxpy.

Over the ``Nu`` free moves ``v`` the linear MPC minimises (docs/design.md section 2.4)::

    J(v) = ||t - G v||^2 + rho ||D v - e1 u_prev||^2
    s.t.   u_min <= v <= u_max,   |D v - e1 u_prev| <= du_max  (if du_max is set)

with ``t`` the tracked reference minus the free response. Only ``t`` and ``u_prev`` change
from one sample to the next. :class:`OSQPProblem` writes the QP in OSQP's form once,

    P = 2 (G'G + rho D'D),  q = -2 G't - 2 rho D'e1 u_prev,
    A = [I; D],  l = [u_min; -du_max + e1 u_prev],  u = [u_max; du_max + e1 u_prev],

factorises it once and per sample only updates ``q``, ``l`` and ``u`` (a few microseconds),
so a step costs OSQP's own iterations. :class:`CvxpyProblem` is the same QP written in
cvxpy with Parameters, the readable reference: cvxpy re-applies the parameters through its
canonicalisation every sample (about 1.5 ms). Both return a :class:`QPResult`; its ``cost``
is ``J`` at the solver's solution (cvxpy's ``problem.value``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

__all__ = ["CvxpyProblem", "OSQPProblem", "QPResult"]


@dataclass
class QPResult:
    """The outcome of one solve.

    Parameters
    ----------
    solved : bool
        Whether the solver reached its tolerances.
    status : str
        The status in cvxpy's words (``'optimal'`` on success; the direct path adds
        OSQP's own status in parentheses on a failure).
    v : ndarray or None
        The free moves, None when not solved.
    cost : float
        ``J(v)`` including its constant part; NaN when not solved.
    iterations : int
        Solver iterations.
    """

    solved: bool
    status: str
    v: np.ndarray | None
    cost: float
    iterations: int


#: OSQP's (>= 1.0) status values in cvxpy's words (cvxpy's OSQP interface, STATUS_MAP), so
#: a failed step reads the same on both paths; OSQP's own status follows in parentheses.
_CVXPY_STATUS = {1: "optimal", 2: "optimal_inaccurate", 3: "infeasible",
                 4: "infeasible_inaccurate", 5: "unbounded", 6: "unbounded_inaccurate",
                 7: "user_limit", 8: "user_limit", 10: "solver_error", 11: "solver_error"}


def _solver_settings(config):
    """OSQP settings of both paths: the configured tolerances, no polishing, warm starts.

    cvxpy's OSQP interface polishes only the first solve of a cached problem (and whenever
    P or A change, which they never do here), so every receding-horizon step it runs is
    unpolished; the direct path does the same so that both solve the same problem to the
    same tolerance.
    """
    return {"eps_abs": config.eps_abs, "eps_rel": config.eps_rel,
            "max_iter": config.max_iter, "warm_starting": True, "polishing": False,
            "verbose": False}


class OSQPProblem:
    """The linear MPC's QP set up in OSQP once, re-solved with new ``t`` and ``u_prev``.

    Parameters
    ----------
    G : ndarray, shape (n_track, Nu)
        Map from the free moves to the tracked predictions.
    D : ndarray, shape (Nu, Nu)
        Move (difference) matrix.
    e1 : ndarray, shape (Nu,)
        First unit vector.
    config : LinearMPCConfig
        ``rho``, the bounds ``u_min``, ``u_max``, ``du_max`` and the OSQP settings.
    """

    def __init__(self, G, D, e1, config):
        c = config
        nu = G.shape[1]
        self._rho = float(c.rho)
        self._Gt2 = -2.0 * G.T                           # q = Gt2 @ t + qu * u_prev
        self._qu = -2.0 * self._rho * (D.T @ e1)
        H = 2.0 * (G.T @ G + self._rho * D.T @ D)
        P = sp.csc_matrix(np.triu(H))
        rows = [np.eye(nu)]
        lower, upper = [np.full(nu, c.u_min)], [np.full(nu, c.u_max)]
        self._has_moves = c.du_max is not None
        if self._has_moves:
            rows.append(D)
            lower.append(np.full(nu, -c.du_max))
            upper.append(np.full(nu, c.du_max))
        self._l0 = np.concatenate(lower)
        self._u0 = np.concatenate(upper)
        # u_prev shifts the first move row only (after the nu bound rows)
        self._shift = np.zeros(self._l0.size)
        if self._has_moves:
            self._shift[nu:] = e1
        A = sp.csc_matrix(np.vstack(rows))
        self._solver = osqp.OSQP()
        self._solver.setup(P, np.zeros(nu), A, self._l0, self._u0,
                           **_solver_settings(c))

    def solve(self, t, u_prev, warm=None):
        """Solve for the target `t` and the last input `u_prev`.

        Parameters
        ----------
        t : ndarray, shape (n_track,)
            Tracked reference minus the free response.
        u_prev : float
            The last applied input.
        warm : ndarray, shape (Nu,), optional
            A primal starting point (the shifted previous plan); otherwise OSQP starts from
            its last solution.

        Returns
        -------
        QPResult
        """
        q = self._Gt2 @ t + self._qu * u_prev
        if self._has_moves:
            shift = self._shift * u_prev
            self._solver.update(q=q, l=self._l0 + shift, u=self._u0 + shift)
        else:
            self._solver.update(q=q)
        if warm is not None:
            self._solver.warm_start(x=warm)
        result = self._solver.solve(raise_error=False)
        info = result.info
        if info.status != "solved":
            status = (f"{_CVXPY_STATUS.get(int(info.status_val), 'solver_error')} "
                      f"({info.status})")
            return QPResult(False, status, None, float("nan"), int(info.iter))
        constant = float(t @ t) + self._rho * u_prev * u_prev
        return QPResult(True, "optimal", np.array(result.x, dtype=float),
                        float(info.obj_val) + constant, int(info.iter))


class CvxpyProblem:
    """The same QP in cvxpy (disciplined parametrized programming), solved by OSQP.

    Parameters
    ----------
    G : ndarray, shape (n_track, Nu)
        Map from the free moves to the tracked predictions.
    D : ndarray, shape (Nu, Nu)
        Move (difference) matrix.
    e1 : ndarray, shape (Nu,)
        First unit vector.
    config : LinearMPCConfig
        ``rho``, the bounds ``u_min``, ``u_max``, ``du_max`` and the OSQP settings.

    Attributes
    ----------
    problem : cvxpy.Problem
        The parametrized problem (built once).
    """

    def __init__(self, G, D, e1, config):
        import cvxpy as cp  # cvxpy only for the reference path (slow to import)

        c = config
        n = G.shape[0]
        v = cp.Variable(G.shape[1], name="u")
        # one parameter vector (fewer parameter tensors for cvxpy to apply each step):
        # [r - free response over the tracked samples; u(k-1)]
        self._param = cp.Parameter(n + 1, name="target_and_u_prev")
        moves = D @ v - e1 * self._param[n]
        objective = cp.sum_squares(self._param[:n] - G @ v) + c.rho * cp.sum_squares(moves)
        constraints = [v >= c.u_min, v <= c.u_max]
        if c.du_max is not None:
            constraints.append(cp.abs(moves) <= c.du_max)
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        if not self.problem.is_dcp(dpp=True):  # pragma: no cover - guards the formulation
            raise RuntimeError("the linear MPC problem is not DPP; it would be "
                               "re-canonicalised every step.")
        self._v = v
        self._values = np.empty(n + 1)
        self._solver_error = cp.error.SolverError
        # cvxpy's own polishing rule (first solve only) is kept: see _solver_settings
        settings = {k: val for k, val in _solver_settings(c).items()
                    if k not in ("warm_starting", "polishing", "verbose")}
        self._solver_options = {"solver": cp.OSQP, "warm_start": True, **settings}

    def solve(self, t, u_prev, warm=None):
        """Solve for the target `t` and the last input `u_prev`.

        Parameters
        ----------
        t : ndarray, shape (n_track,)
            Tracked reference minus the free response.
        u_prev : float
            The last applied input.
        warm : ndarray, shape (Nu,), optional
            The shifted previous plan, set as the variable's value.

        Returns
        -------
        QPResult
        """
        self._values[:-1] = t
        self._values[-1] = u_prev
        self._param.value = self._values
        if warm is not None:
            self._v.value = warm
        try:
            with warnings.catch_warnings():
                # an inaccurate solve is reported as a failed step, not as a warning
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(**self._solver_options)
            status = self.problem.status
            v = self._v.value
        except self._solver_error as exc:
            status, v = f"solver error ({exc})", None
        stats = self.problem.solver_stats
        iterations = int((stats.num_iters if stats is not None else 0) or 0)
        if status != "optimal" or v is None:
            return QPResult(False, status, None, float("nan"), iterations)
        return QPResult(True, status, np.asarray(v, dtype=float),
                        float(self.problem.value), iterations)
