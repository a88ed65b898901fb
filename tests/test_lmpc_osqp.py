"""The linear MPC's direct OSQP path against its cvxpy reference path (issue 12 item 8).

Both paths pose the same QP to OSQP with the same tolerances; they reach its solution by
different iterates (cvxpy adds variables for the move limits), so they agree to the
solver tolerance, not to the last digit.
"""

import numpy as np
import pytest

from cstrctl import scenarios, simulation
from cstrctl.controllers import LinearMPC, LinearMPCConfig
from cstrctl.plant import CSTR

PLANT = CSTR()
SS = PLANT.steady_states(1.0)[0]


def _pair(**kw):
    return tuple(LinearMPC(PLANT, LinearMPCConfig(qp_interface=qi, **kw))
                 for qi in ("osqp", "cvxpy"))


#: (config changes, state [h, Cb], u_prev, setpoint or preview, disturbance)
PLANS = [
    ({}, SS.x, 1.0, 20.0, 0.0),
    ({}, SS.x, 1.0, 21.0, 0.0),
    ({}, SS.x + np.array([5.0, -0.3]), 2.5, 20.5, 0.05),
    ({}, SS.x, 0.2, np.linspace(20.0, 21.0, 7), -0.1),
    ({"du_max": 0.2}, SS.x, 1.0, 19.0, 0.0),            # the move limit binds
    ({"du_max": 0.2}, SS.x + np.array([-3.0, 0.2]), 3.9, 21.2, 0.02),
    ({"du_max": 0.5, "Nu": 4, "N2": 10}, SS.x, 1.5, 20.2, 0.0),
    ({"N1": 2, "Nu": 3, "rho": 0.2}, SS.x, 1.0, 21.3, 0.0),
    ({}, SS.x, 1.0, 25.0, 0.0),                           # unreachable: u at its bound
]


@pytest.mark.parametrize(("changes", "x", "u_prev", "r", "d"), PLANS)
def test_plans_agree(changes, x, u_prev, r, d):
    fast, ref = _pair(**changes)
    a, b = fast.plan(x, u_prev, r, d), ref.plan(x, u_prev, r, d)
    assert a.success and b.success, (a.message, b.message)
    np.testing.assert_allclose(a.u, b.u, atol=1e-4)
    np.testing.assert_allclose(a.y, b.y, atol=1e-4)
    assert a.cost == pytest.approx(b.cost, rel=1e-6, abs=1e-9)
    assert a.message == b.message == "optimal"
    cfg = fast.config
    assert np.all((cfg.u_min <= a.u) & (a.u <= cfg.u_max))
    if cfg.du_max is not None:
        assert np.all(np.abs(np.diff(np.r_[u_prev, a.u])) <= cfg.du_max + 1e-5)


def test_cost_is_the_objective_with_its_constant():
    fast, _ = _pair()
    sol = fast.plan(SS.x, 1.3, 20.4, 0.01)
    cost, r_track = fast._cost, np.full(fast._cost.n_track, 20.4)
    moves = cost.moves(sol.u, 1.3)
    J = np.sum((r_track - sol.y[cost.sel]) ** 2) + fast.config.rho * moves @ moves
    assert sol.cost == pytest.approx(J, rel=1e-6)


def _closed_loops():
    noisy = scenarios.noise_scenarios("disturbance", levels=(0.02,), seeds=(1,))[0]
    return {"steps": scenarios.scenario("steps"),
            "near-peak": scenarios.scenario("near-peak"),
            "disturbance-noise": noisy,
            "mismatch": scenarios.mismatch_scenario({"k1": 1.1, "Cb1": 0.95}, hold=60.0)}


@pytest.mark.parametrize("name", sorted(_closed_loops()))
@pytest.mark.parametrize("changes", [{}, {"du_max": 0.3}], ids=["free", "du_max"])
def test_closed_loops_agree(name, changes):
    sc = _closed_loops()[name]
    results = [simulation.run_closed_loop(PLANT, ctrl, sc) for ctrl in _pair(**changes)]
    for res in results:
        assert res.success.all(), [m for m in res.status if m]
    iae = [res.metrics().iae for res in results]
    assert iae[0] == pytest.approx(iae[1], rel=1e-3)
    np.testing.assert_allclose(results[0].u, results[1].u, atol=1e-3)


@pytest.mark.parametrize("qp_interface", ["osqp", "cvxpy"])
def test_stopped_solve_is_a_failed_step(qp_interface):
    ctrl = LinearMPC(PLANT, LinearMPCConfig(max_iter=1, qp_interface=qp_interface))
    ctrl.reset(y0=SS.Cb, u0=1.0)
    u = ctrl.step(SS.Cb, 19.0)
    assert u == 1.0 and ctrl.n_failed == 1 and not ctrl.last_info.success
    assert ctrl.last_info.message.startswith("OSQP status: user_limit")
    sol = ctrl.plan(SS.x, 1.0, 19.0)
    assert not sol.success and np.isnan(sol.u).all() and np.isnan(sol.cost)


def test_direct_path_names_the_osqp_status():
    ctrl = LinearMPC(PLANT, LinearMPCConfig(max_iter=1))
    assert "maximum iterations reached" in ctrl.plan(SS.x, 1.0, 19.0).message


def test_warm_plan_is_used():
    fast, _ = _pair()
    cold = fast.plan(SS.x, 1.0, 20.0)
    again = fast._solve(SS.x - fast.x_op, 0.0, 20.0, 1.0, warm=cold.u)
    np.testing.assert_allclose(again.u, cold.u, atol=1e-5)
    assert again.iterations <= cold.iterations


def test_reference_path_keeps_its_problem():
    fast, ref = _pair()
    assert fast.problem is None
    assert ref.problem.is_dcp(dpp=True)


@pytest.mark.parametrize(("value", "exc"), [("OSQP", ValueError), ("scipy", ValueError),
                                            ("", ValueError), (None, ValueError)])
def test_bad_qp_interface(value, exc):
    with pytest.raises(exc, match=r"`qp_interface` must be one of \('osqp', 'cvxpy'\)"):
        LinearMPCConfig(qp_interface=value)
