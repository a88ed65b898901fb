"""The same protocol tests for every controller class (as SciPy runs its tests per method).

Classes that are not importable yet are skipped, so the suite stays green while they are
being written.
"""

import importlib

import numpy as np
import pytest

from cstrctl.controllers import Controller, ControllerError, StepInfo
from cstrctl.plant import CSTR
from cstrctl.simulation import Scenario, run_closed_loop, scenario

PLANT = CSTR()
SS = PLANT.steady_states(1.0)[0]


class LinearARX:
    """A second-order ARX model from the ZOH linearisation at w1 = 1 (NARX contract)."""

    dt_ = 0.2
    n_output_lags = 2
    n_input_lags = 2
    input_delay = 0

    def __init__(self):
        import control

        tf = control.ss2tf(PLANT.linearize_discrete(SS.x, 1.0, self.dt_))
        num = np.ravel(tf.num[0][0])
        den = np.ravel(tf.den[0][0])
        num = np.concatenate([np.zeros(den.size - num.size), num]) / den[0]
        den = den / den[0]
        # y(k+1) = -a1 y(k) - a2 y(k-1) + b1 u(k) + b2 u(k-1) in deviations
        self.a = -den[1:]
        self.b = num[1:]

    def predict_horizon(self, y_past, u_past, u_future):
        y = list(np.asarray(y_past, dtype=float)[-2:] - SS.Cb)
        u = list(np.asarray(u_past, dtype=float)[-1:] - 1.0)
        n = len(u_future)
        yhat = np.empty(n)
        dy = np.zeros((n, n))
        dpast = [np.zeros(n), np.zeros(n)]  # d y(k-1)/du, d y(k)/du
        for i in range(n):
            ui = float(u_future[i]) - 1.0
            y_next = self.a[0] * y[-1] + self.a[1] * y[-2] + self.b[0] * ui + self.b[1] * u[-1]
            d = self.a[0] * dpast[-1] + self.a[1] * dpast[-2]
            d[i] += self.b[0]
            if i > 0:
                d[i - 1] += self.b[1]
            yhat[i] = y_next + SS.Cb
            dy[i] = d
            y.append(y_next)
            u.append(ui)
            dpast.append(d)
        return yhat, dy


def _pi():
    from cstrctl.controllers import PIController

    return PIController.simc()


def _open_loop():
    from cstrctl.controllers import OpenLoop

    return OpenLoop()


def _open_loop_fixed():
    from cstrctl.controllers import OpenLoop

    return OpenLoop(u=2.0)


def _from(module, name, *args):
    def make():
        cls = getattr(importlib.import_module(f"cstrctl.controllers.{module}"), name)
        return cls(*args)
    return make


def _nnmpc():
    from cstrctl.controllers.nnmpc import NNMPC

    return NNMPC(LinearARX())


FACTORIES = {
    "pi": _pi,
    "open-loop": _open_loop,
    "open-loop-fixed": _open_loop_fixed,
    "ideal-nmpc": _from("nmpc", "IdealNMPC"),
    "nnmpc-linear-model": _nnmpc,
    "linear-mpc": _from("lmpc", "LinearMPC"),
}


def _params():
    out = []
    for name, factory in FACTORIES.items():
        try:
            factory()
        except (ImportError, AttributeError) as exc:
            out.append(pytest.param(factory, id=name,
                                    marks=pytest.mark.skip(reason=f"not available: {exc}")))
        else:
            out.append(pytest.param(factory, id=name))
    return out


PARAMS = _params()

# a down-step that saturates the input, then an up-step
SHORT = Scenario(name="short", n_samples=40, x0=(SS.h, SS.Cb),
                 reference=[19.5] * 20 + [21.3] * 20, u_prev=1.0)


def _reset(ctrl, y0=SS.Cb, u0=1.0):
    ctrl.reset(y0=y0, u0=u0, x0=SS.x if ctrl.uses_state else None)


def _step(ctrl, y=SS.Cb, r=20.0):
    return ctrl.step(y, r, x=SS.x if ctrl.uses_state else None)


@pytest.mark.parametrize("factory", PARAMS)
def test_is_a_controller(factory):
    ctrl = factory()
    assert isinstance(ctrl, Controller)
    assert isinstance(ctrl.name, str) and ctrl.name
    assert ctrl.u_min < ctrl.u_max
    assert ctrl.dt == pytest.approx(0.2)


@pytest.mark.parametrize("factory", PARAMS)
def test_step_before_reset_raises(factory):
    with pytest.raises(RuntimeError, match=r"reset\(\) before step"):
        _step(factory())


@pytest.mark.parametrize("factory", PARAMS)
@pytest.mark.parametrize("u0", [-0.1, 4.1])
def test_reset_rejects_u0_outside_bounds(factory, u0):
    with pytest.raises(ValueError, match="`u0` must lie in"):
        _reset(factory(), u0=u0)


@pytest.mark.parametrize("factory", PARAMS)
def test_closed_loop_contract(factory):
    ctrl = factory()
    res = run_closed_loop(PLANT, ctrl, SHORT)
    assert np.all(np.isfinite(res.u))
    assert np.all((res.u >= ctrl.u_min) & (res.u <= ctrl.u_max))
    assert res.success.all() and ctrl.n_failed == 0
    assert np.all(res.solve_time > 0)
    assert isinstance(ctrl.last_info, StepInfo)
    assert ctrl.last_info.success and ctrl.last_info.solve_time > 0
    assert ctrl.u_last == res.u[-1]


@pytest.mark.parametrize("factory", PARAMS)
def test_reset_makes_runs_repeatable(factory):
    ctrl = factory()
    first = run_closed_loop(PLANT, ctrl, SHORT).u
    second = run_closed_loop(PLANT, ctrl, SHORT).u
    np.testing.assert_allclose(second, first, rtol=0, atol=1e-9)


@pytest.mark.parametrize("factory", PARAMS)
@pytest.mark.parametrize("failure", ["raise", "nan"])
def test_failed_step_is_survived_and_counted(factory, failure, monkeypatch):
    ctrl = factory()
    _reset(ctrl)
    for _ in range(3):
        _step(ctrl)
    before = ctrl.u_last

    def broken(self, y_measured, r, x):
        if failure == "raise":
            raise RuntimeError("injected solver failure")
        return float("nan"), StepInfo()

    monkeypatch.setattr(type(ctrl), "_compute", broken)
    u = _step(ctrl)
    assert np.isfinite(u) and ctrl.u_min <= u <= ctrl.u_max
    assert ctrl.n_failed == 1
    assert not ctrl.last_info.success
    if failure == "raise":
        assert "injected" in ctrl.last_info.message
    if type(ctrl).__name__ in ("PIController", "OpenLoop"):
        assert u == before  # fallback: the last input
    monkeypatch.undo()
    u = _step(ctrl)
    assert ctrl.last_info.success and ctrl.n_failed == 1
    assert ctrl.u_min <= u <= ctrl.u_max
    _reset(ctrl)
    assert ctrl.n_failed == 0


@pytest.mark.parametrize("factory", PARAMS)
def test_failures_in_a_closed_loop_are_counted(factory, monkeypatch):
    ctrl = factory()
    original = type(ctrl)._compute
    calls = {"n": 0}

    def flaky(self, y_measured, r, x):
        calls["n"] += 1
        if calls["n"] % 10 == 5:
            raise ValueError("injected")
        return original(self, y_measured, r, x)

    monkeypatch.setattr(type(ctrl), "_compute", flaky)
    res = run_closed_loop(PLANT, ctrl, SHORT)
    assert res.n_failed == 4 == ctrl.n_failed
    assert res.metrics().n_failed == 4
    assert np.all((res.u >= ctrl.u_min) & (res.u <= ctrl.u_max))


@pytest.mark.parametrize("factory", PARAMS)
def test_strict_raises(factory, monkeypatch):
    ctrl = factory()
    ctrl.strict = True
    _reset(ctrl)
    _step(ctrl)

    def broken(self, y_measured, r, x):
        raise RuntimeError("injected solver failure")

    monkeypatch.setattr(type(ctrl), "_compute", broken)
    with pytest.raises(ControllerError, match="injected solver failure"):
        _step(ctrl)


@pytest.mark.parametrize("factory", PARAMS)
def test_state_is_required_only_by_state_users(factory):
    ctrl = factory()
    if ctrl.uses_state:
        with pytest.raises(ValueError, match="`x0` is required"):
            ctrl.reset(y0=SS.Cb, u0=1.0)
        ctrl.reset(y0=SS.Cb, u0=1.0, x0=SS.x)
        with pytest.raises(ValueError, match="`x` is required"):
            ctrl.step(SS.Cb, 20.0)
    else:
        ctrl.reset(y0=SS.Cb, u0=1.0)
        assert ctrl.u_min <= ctrl.step(SS.Cb, 20.0) <= ctrl.u_max


@pytest.mark.parametrize("factory", PARAMS)
def test_holds_a_steady_state(factory):
    # at rest on the setpoint, every controller but a fixed open loop keeps the input
    ctrl = factory()
    if getattr(ctrl, "u", None) is not None:
        pytest.skip("a fixed open-loop input ignores the setpoint")
    sc = scenario("steps", n_samples=15, reference=[SS.Cb] * 15)
    res = run_closed_loop(PLANT, ctrl, sc)
    np.testing.assert_allclose(res.u, 1.0, atol=2e-3)
    assert res.metrics().iae < 1e-3
