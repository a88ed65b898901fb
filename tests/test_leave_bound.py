"""A plan pinned at a bound is solved again from the other bound
(:meth:`cstrctl.controllers._receding.PredictiveController._leave_bound`).

The predictions here are a static saturating map ``y(k+j) = g(u(k+j-1))``, flat near the
upper bound: from a warm start at that bound a local solver sees no gain worth the move
penalty (the trap the NNMPC met on a plant whose short-term response saturates at large
inputs), while the setpoint is far cheaper to reach from the lower bound.
"""

import numpy as np
import pytest

from cstrctl._constants import METHODS
from cstrctl.controllers import MPCConfig, _receding
from cstrctl.controllers._receding import PredictiveController

#: The local solvers (the 'matlab' method takes a fixed two iterations per sample).
LOCAL = [m for m in METHODS if m != "matlab"]


class SaturatingMap(PredictiveController):
    """``y(k+j) = g(u(k+j-1))`` with ``g`` a logistic of slope `slope` centred at `centre`."""

    def __init__(self, method, *, centre=1.0, slope=4.0, sign=1.0, **config):
        super().__init__(MPCConfig(**config), method, max_iter=100, tol=1e-10)
        self.centre, self.slope, self.sign = centre, slope, sign
        self.n_predictions = 0

    def _predict(self, u_full):
        self.n_predictions += 1
        g = 1.0 / (1.0 + np.exp(-self.slope * self.sign * (u_full - self.centre)))
        return g, np.diag(self.sign * self.slope * g * (1.0 - g))

    def _compute(self, y_measured, r, x):  # pragma: no cover - not stepped here
        raise NotImplementedError

    def _reset(self):  # pragma: no cover - not stepped here
        raise NotImplementedError


def _grid_minimum(ctl, r, u_prev, n=81):
    """The least cost over a grid of plans (every pair of moves): the global minimum the
    solve must reach, to the grid's resolution."""
    r_track = ctl._cost.reference(r)
    grid = np.linspace(ctl.config.u_min, ctl.config.u_max, n)
    return min(ctl._plan_cost(np.array([a, b]), r_track, u_prev) for a in grid for b in grid)


@pytest.mark.parametrize("method", LOCAL)
@pytest.mark.parametrize(("centre", "target"), [(1.0, 0.2), (1.5, 0.1), (0.8, 0.3)])
def test_a_plan_stuck_at_the_upper_bound_reaches_the_global_minimum(method, centre, target):
    ctl = SaturatingMap(method, centre=centre)
    solution = ctl._solve(target, 4.0)            # warm start at the upper bound
    assert solution.success and solution.u[0] < 2.0
    assert solution.cost <= _grid_minimum(ctl, target, 4.0) + 1e-6


@pytest.mark.parametrize("centre", [1.0, 1.5])
def test_without_the_other_starts_gauss_newton_stays_at_the_bound(centre, monkeypatch):
    """The trap is real: the warm start's own solve stays at the bound."""
    monkeypatch.setattr(SaturatingMap, "_leave_bound", lambda self, found, *args: found)
    ctl = SaturatingMap("gauss-newton", centre=centre)
    solution = ctl._solve(0.2, 4.0)
    assert np.all(solution.u > 3.9) and np.all(solution.y > 0.9)
    assert solution.cost > 5 * _grid_minimum(ctl, 0.2, 4.0)


@pytest.mark.parametrize("method", LOCAL)
def test_a_plan_stuck_at_the_lower_bound_is_mirrored(method):
    # the map falls with the input (as on the plant's falling branch): flat near u_min
    ctl = SaturatingMap(method, centre=3.0, sign=-1.0)
    solution = ctl._solve(0.2, 0.0)
    assert solution.u[0] > 2.0
    assert solution.cost <= _grid_minimum(ctl, 0.2, 0.0) + 1e-6


@pytest.mark.parametrize("method", LOCAL)
def test_a_plan_off_the_bounds_costs_no_extra_prediction(method, monkeypatch):
    calls = []
    original = SaturatingMap._leave_bound

    def leave(self, found, *args):
        before = self.n_predictions
        out = original(self, found, *args)
        calls.append(self.n_predictions - before)
        return out

    monkeypatch.setattr(SaturatingMap, "_leave_bound", leave)
    ctl = SaturatingMap(method)
    solution = ctl._solve(0.5, 1.0)               # g(1) = 0.5: the plan stays inside
    assert 0.0 < solution.u[0] < 4.0 and calls == [0]


def test_a_bound_that_is_the_optimum_is_kept():
    # the setpoint above the map's range: the upper bound is where the cost is least
    ctl = SaturatingMap("gauss-newton")
    solution = ctl._solve(1.2, 4.0)
    assert np.all(solution.u == 4.0)


@pytest.mark.parametrize(("other_cost", "kept"), [(0.70, "other"), (0.80, "found"),
                                                  (1.10, "found")])
def test_the_other_plan_must_be_clearly_cheaper(monkeypatch, other_cost, kept):
    # a model off the plant predicts small gains wrongly: a jump across the input range
    # is taken only for a cost below ESCAPE_RATIO of the pinned plan's
    assert _receding.ESCAPE_RATIO == 0.75
    ctl = SaturatingMap("gauss-newton")
    lb, ub = np.zeros(2), np.full(2, 4.0)
    found = (np.array([4.0, 4.0]), True, 0, "converged", 1)
    other = (np.array([0.5, 0.5]), True, 0, "converged", 3)
    costs = {4.0: 1.0, 0.0: 0.5, 0.5: other_cost}   # by the plan's first move
    monkeypatch.setattr(SaturatingMap, "_plan_cost", lambda self, v, r, u: costs[float(v[0])])
    monkeypatch.setattr(SaturatingMap, "_minimise", lambda self, v0, r, u, lb, ub: other)
    out = ctl._leave_bound(found, np.zeros(7), 4.0, lb, ub)
    assert out is {"other": other, "found": found}[kept]
