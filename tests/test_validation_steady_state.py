"""The steady-state check against truth: models whose steady-state maps are known.

Each model below is a first-order lag towards a known map ``g(u)``,
``y(k+1) = a y(k) + (1 - a) g(u(k))``, so its steady state on a held ``u`` is ``g(u)``
exactly (stable for ``|a| < 1``, unstable for ``a > 1`` and, oscillating, for
``a < -1``). With ``g`` the plant's map plus an offset, mirrored on either branch,
shifted or unstable, the check must give the known errors, the known wrong-sign ranges
and the known verdicts, over several plants and grids.
"""

import functools

import numpy as np
import pytest

from cstrctl import CSTR, CSTRParams
from cstrctl.validation import check_steady_states, control_region_inputs
from cstrctl.validation.steady_state import GAIN_FLOOR

PLANTS = [CSTR(), CSTR(CSTRParams().replace(k1=1.1)), CSTR(CSTRParams().replace(Cb1=23.0))]


def plant_map(plant):
    """The plant's upper-branch steady state as a function of the input (memoised: the
    check holds each input for hundreds of samples)."""
    return functools.lru_cache(maxsize=None)(lambda u: plant.steady_states(float(u))[0].Cb)


class LagModel:
    """``y(k+1) = a y(k) + (1 - a) g(u(k))``: steady state ``g(u)``, stable for |a| < 1."""

    n_output_lags, n_input_lags, input_delay = 1, 1, 0

    def __init__(self, g, a=0.8):
        self.g, self.a = g, a

    max_lag_ = 1

    def step(self, y, u):
        return self.a * y + (1.0 - self.a) * self.g(u)

    def predict_horizon(self, y_past, u_past, u_future):
        y, out = float(y_past[-1]), []
        for u in u_future:
            y = self.step(y, u)
            out.append(y)
        return np.array(out), np.zeros((len(out), len(out)))

    def simulate(self, u, y_init):
        y = [float(y_init[0])]
        for k in range(1, len(u)):
            y.append(self.step(y[-1], u[k - 1]))
        return np.array(y)


class CubicModel(LagModel):
    """``y(k+1) = r + 0.5 e + 0.03 e**3`` with ``e = y - r``, ``r = g(u) + 3``: at rest at
    ``r`` (stable there, slope 0.5), while the one-step map's slope is 0 near the
    plant's steady state (``e = -3``), where a Newton start alone stalls."""

    def step(self, y, u):
        r = self.g(u) + 3.0
        e = y - r
        return r + 0.5 * e + 0.03 * e ** 3


def control_grid(plant, low=18.5, n=41):
    """The inputs at which `plant` rests at or above `low` (both branches)."""
    return control_region_inputs(plant, low, n)


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("offset", [0.0, 0.3, -0.7])
def test_a_model_resting_at_the_plants_map_plus_an_offset(plant, offset):
    g = plant_map(plant)
    u = control_grid(plant)
    check = check_steady_states(LagModel(lambda w: g(w) + offset), plant, u)
    np.testing.assert_allclose(check.errors, offset, atol=1e-7)
    assert check.max_error == pytest.approx(abs(offset), abs=1e-7)
    assert check.verdict == "passed" and check.problems() == []
    assert check.missing.size == 0 and check.wrong_sign == []


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("split", [0.3, 0.6])
def test_a_map_mirrored_on_part_of_the_grid_fails_there(plant, split):
    # the model's map falls where the plant's rises, below the input u_s, like a model
    # whose gain has the wrong sign at small inputs
    g = plant_map(plant)
    u = control_grid(plant)
    u_s = u[0] + split * (plant.peak().w1 - u[0])
    check = check_steady_states(LagModel(lambda w: 2 * g(u_s) - g(w) if w < u_s else g(w)),
                                plant, u)
    assert check.verdict == "failed"
    (a, b), = check.wrong_sign
    assert a == u[0]
    # the last wrong interval is the one that holds u_s (or ends on it)
    step = u[1] - u[0]
    assert u_s - step <= b <= u_s + step
    assert "wrong sign" in check.problems()[0]


@pytest.mark.parametrize("plant", PLANTS)
@pytest.mark.parametrize("split", [0.3, 0.7])
def test_a_map_mirrored_on_part_of_the_falling_branch_fails_there(plant, split):
    # the model's map keeps rising where the plant's falls, above the input u_s
    g = plant_map(plant)
    u = control_grid(plant)
    peak = plant.peak().w1
    u_s = peak + split * (u[-1] - peak)
    check = check_steady_states(LagModel(lambda w: 2 * g(u_s) - g(w) if w > u_s else g(w)),
                                plant, u)
    assert check.verdict == "failed"
    (a, b), = check.wrong_sign
    step = u[1] - u[0]
    assert u_s - step <= a <= u_s + step and b == u[-1]


@pytest.mark.parametrize("plant", PLANTS)
def test_a_model_found_where_it_rests_not_where_newton_starts(plant):
    g = plant_map(plant)
    u = control_grid(plant, n=9)
    check = check_steady_states(CubicModel(g), plant, u)
    np.testing.assert_allclose(check.errors, 3.0, atol=1e-6)
    assert check.verdict == "passed"


@pytest.mark.parametrize("plant", PLANTS)
def test_a_peak_one_grid_step_off_is_not_a_wrong_sign(plant):
    g = plant_map(plant)
    u = control_grid(plant)
    step = u[1] - u[0]
    check = check_steady_states(LagModel(lambda w: g(w - step)), plant, u)
    # the intervals beside the peak change sign, but the plant's slope there is below the
    # floor: not judged
    slope = np.abs(np.diff(check.plant) / np.diff(u))
    differs = np.sign(np.diff(check.model)) != np.sign(np.diff(check.plant))
    assert differs.any()
    assert np.all(slope[differs] < GAIN_FLOOR * slope.max())
    assert check.verdict == "passed"


@pytest.mark.parametrize("a", [1.2, 2.0, -1.5, -1.05])
def test_an_unstable_model_has_no_steady_state(a):
    plant = CSTR()
    u = control_grid(plant, n=9)
    check = check_steady_states(LagModel(plant_map(plant), a=a), plant, u)
    assert check.missing.size == u.size and np.isnan(check.max_error)
    assert check.verdict == "failed"
    assert "no stable steady state at 9 of 9" in check.problems()[0]
    d = check.to_dict()
    assert d["max_abs_error"] is None and d["n_missing"] == 9 and d["verdict"] == "failed"


@pytest.mark.parametrize("bounds", [{}, {"u_min": 0.5}, {"u_max": 1.2}, {"u_min": 0.6,
                                                                     "u_max": 3.0}])
@pytest.mark.parametrize("low", [18.5, 19.07, 20.0, 21.0])
def test_the_control_region_is_where_the_plant_rests_at_or_above_the_lowest(bounds, low):
    plant = CSTR(CSTRParams().replace(**bounds))
    p = plant.params
    grid = control_region_inputs(plant, low, 81)
    fine = np.linspace(p.u_min, p.u_max, 2001)
    above = fine[np.array([plant.steady_states(w)[0].Cb for w in fine]) >= low]
    # the grid spans the inputs within the bounds at which the plant rests at or above
    assert grid[0] == pytest.approx(above[0], abs=2e-3)
    assert grid[-1] == pytest.approx(above[-1], abs=2e-3)
    assert all(plant.steady_states(w)[0].Cb >= low - 1e-9 for w in grid)


def test_no_control_region_above_the_peak():
    plant = CSTR()
    assert control_region_inputs(plant, plant.peak().Cb + 0.01) is None
    assert control_region_inputs(CSTR(CSTRParams().replace(u_max=0.3)), 19.0) is None


@pytest.mark.parametrize("grid", [[1.0], [1.0, 0.5], [1.0, 1.0, 2.0], [[1.0, 2.0]]])
def test_a_bad_grid_is_a_clear_error(grid):
    with pytest.raises(ValueError, match="u_grid"):
        check_steady_states(LagModel(plant_map(CSTR())), CSTR(), grid)
