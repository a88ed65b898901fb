"""The tank windows carried between horizon calls (cstrctl.narx._horizon.TankWindows).

Against truth: the rows' tank contents of every call, whatever the calls before it
(fresh, repeated, moved on by one sample, jumped, moved back), equal the two code paths
that computed them from scratch before the windows were carried (their loops are copied
below: the compiled row-by-row kernel and the numpy loop), bit for bit, on the compiled
and the numpy paths, for several seeds, tanks, window lengths, delays and horizons; a
controller's closed loop is the same with the carried windows as with windows computed
afresh at every call; and a history that moves on one sample at a time computes no
window from scratch between its blocks.
"""

import math

import numpy as np
import pytest

from cstrctl import CSTR
from cstrctl.controllers import NNMPC, NNMPCConfig
from cstrctl.narx import NARXModel, _horizon
from cstrctl.narx._embedding import _check_tanks, tank_coefficients, tank_step
from cstrctl.narx._kernel import tank_windows_kernel
from cstrctl.simulation import run_closed_loop, scenario

pytestmark = pytest.mark.filterwarnings("ignore::sklearn.exceptions.ConvergenceWarning")

HAS_NUMBA = tank_windows_kernel() is not None


def _rows_compiled_before(u_ext, p, nk, L, N, tb, tc):
    """The compiled kernel's source before the windows were carried: each row's window
    run on its own, oldest input first."""
    nt = tb.size
    S = np.empty((N, nt))
    for i in range(N):
        first = p - nk + i - (L - 1)
        last = min(p, p - nk + i + 1)
        for t in range(nt):
            z = ((u_ext[first] + tc[t]) / tb[t]) ** 2
            for idx in range(first, last):
                z = z + ((u_ext[idx] + tc[t]) - tb[t] * math.sqrt(max(z, 0.0)))
            S[i, t] = z
    return S


def _rows_numpy_before(u_ext, p, nk, L, N, tb, tc):
    """The numpy path before the windows were carried: all rows per input, masked."""
    rows = np.arange(N)
    first = p - nk + rows - (L - 1)
    last = np.minimum(p, p - nk + rows + 1)
    z = ((u_ext[first][:, None] + tc) / tb) ** 2
    for idx in range(int(first.min()), p):
        inside = ((first <= idx) & (idx < last))[:, None]
        z = np.where(inside, tank_step(z, u_ext[idx], tb, tc), z)
    return z


@pytest.fixture(params=["compiled", "numpy"])
def path(request, monkeypatch):
    """Run the compiled kernels (when numba is installed) or the numpy paths."""
    if request.param == "compiled" and not HAS_NUMBA:
        pytest.skip("numba is not installed: only the numpy paths run")
    if request.param == "numpy":
        monkeypatch.setattr(_horizon, "tank_windows_kernel", lambda: None)
        monkeypatch.setattr(_horizon, "tank_advance_kernel", lambda: None)
    return request.param


def _call_sequence(rng, n_inputs, p):
    """Start indices of the histories of a sequence of calls: moved on by one sample
    (a controller), repeated (its estimate), jumped, moved on by two, moved back."""
    starts = [int(rng.integers(0, 50))]
    for move in [1] * 30 + [0, 1, 0, 1, 1] + [int(rng.integers(60, 200))] + [1] * 10 \
            + [2, 1, -1, 1, -3] + [1] * 20:
        starts.append(min(max(starts[-1] + move, 0), n_inputs - p))
    return starts


@pytest.mark.parametrize(("tanks", "L", "nk", "N"), [
    (((275.0, 0.1),), 3000, 0, 7),          # TANK_PARAMS
    (((6.0, 0.5), (15.0, 1.0)), 60, 0, 9),
    (((3.0, 0.0), (40.0, 0.5)), 35, 2, 12),
    (((5.0, 0.1),), 20, 1, 20),             # the longest horizon the window allows
    (((8.0, 2.0),), 300, 3, 1),
])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_carried_rows_equal_the_rows_computed_from_scratch(path, tanks, L, nk, N, seed):
    rng = np.random.default_rng(seed)
    p = nk + L
    # steps with long holds and spikes: the contents sweep the tank's whole range
    u = np.repeat(rng.uniform(0.0, 4.0, 3 * p // 10 + 500), 10)
    u[rng.integers(0, u.size, 20)] = 0.0
    tb, tc = tank_coefficients(_check_tanks(tanks, L))
    windows = _horizon.TankWindows(nk, L, tb, tc)
    for call, start in enumerate(_call_sequence(rng, u.size, p)):
        u_ext = np.ascontiguousarray(u[start:start + p])
        got = windows.rows(u_ext, N)
        if L * N < 10_000 or call % 8 == 0:  # the interpreted loops are slow on long windows
            np.testing.assert_array_equal(got, _rows_compiled_before(u_ext, p, nk, L, N, tb,
                                                                     tc))
        np.testing.assert_array_equal(got, _rows_numpy_before(u_ext, p, nk, L, N, tb, tc))
        # a horizon reads the row's outflow: q = b sqrt(z) - c, never a NaN
        assert np.all(np.isfinite(got))


def test_a_history_that_moves_on_computes_no_window_between_blocks(monkeypatch):
    tanks, L = ((40.0, 0.1),), 400
    tb, tc = tank_coefficients(_check_tanks(tanks, L))
    computed = []
    original = _horizon._tank_windows

    def counted(u_ext, a, b, *args):
        computed.append(b - a)
        return original(u_ext, a, b, *args)

    monkeypatch.setattr(_horizon, "_tank_windows", counted)
    windows = _horizon.TankWindows(0, L, tb, tc)
    u = np.random.default_rng(3).uniform(0.0, 4.0, L + 600)
    for k in range(600):
        windows.rows(np.ascontiguousarray(u[k:k + L]), 7)
        windows.rows(np.ascontiguousarray(u[k:k + L]), 1)  # the estimate's call
    ahead = _horizon.TANK_WINDOWS_AHEAD
    # the first call its own 7 rows, then one block per `ahead` steps (never past the
    # window's L - 1 starts)
    assert computed[0] == 7
    assert sum(computed) <= 7 + math.ceil(600 / ahead) * (ahead + 7)
    assert len(computed) <= 1 + math.ceil(600 / ahead)


def _tank_model(record, seed):
    u, y = record(seed, 300)
    return NARXModel(1, 1, hidden_layer_size=4, input_tanks=((50.0, 0.1),),
                     tank_length=400, max_nfev=30, random_state=seed).fit(u, y, dt=0.2)


class _Fresh(_horizon.TankWindows):
    """Windows computed from scratch at every call: no state carried."""

    __slots__ = ()

    def rows(self, u_ext, N):
        self._state = None
        return super().rows(u_ext, N)


@pytest.mark.parametrize("seed", [0, 1])
def test_closed_loop_is_the_same_with_carried_windows(path, seed, tank_like_record):
    model = _tank_model(tank_like_record, seed)
    plant = CSTR()
    sc = scenario("steps", n_samples=120, reference=[21.0] * 60 + [20.0] * 60)
    config = NNMPCConfig(bias_correction="kalman")
    model.prepare_horizon(np.ones(1), np.ones(model.n_input_history_), 7)  # the cache
    carried = run_closed_loop(plant, NNMPC(model, config), sc)
    cache = model.__dict__["_horizon_cache"]
    windows = cache["tank_windows"]
    cache["tank_windows"] = _Fresh(windows.nk, windows.length, windows.tb, windows.tc)
    fresh = run_closed_loop(plant, NNMPC(model, config), sc)
    np.testing.assert_array_equal(carried.u, fresh.u)
    np.testing.assert_array_equal(carried.y, fresh.y)
