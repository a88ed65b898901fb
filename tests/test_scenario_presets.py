"""The named scenarios on the default plant and on others (docs/design.md section 3).

On the default plant every preset is the literal experiment of the design document, bit
for bit (the default run's numbers rest on them); on another plant each setpoint keeps
its fraction of the branch's reachable range, stays reachable on that branch, and the
run starts at rest on that plant.
"""

import numpy as np
import pytest

from cstrctl._constants import SCENARIOS
from cstrctl.controllers import IdealNMPC, NMPCConfig
from cstrctl.excitation import random_staircase
from cstrctl.plant import CSTR, CSTRParams
from cstrctl.scenarios import (
    MISMATCH_SETPOINTS,
    map_setpoints,
    mismatch_scenario,
    reachable_range,
    scenario,
)
from cstrctl.simulation import run_closed_loop

NOMINAL = CSTR()
#: Plants other than the default: README's example, two parameter sets, tighter bounds.
PLANTS = {
    "readme": CSTRParams(Cb1=26.0, k1=1.2, w2=0.12),
    "p2": CSTRParams(Cb1=24.0, k1=0.9, w2=0.09),
    "p3": CSTRParams(Cb1=25.5, k2=1.1, Cb2=0.2),
    "k1-0.8": CSTRParams(k1=0.8),
    "bounds": CSTRParams(u_min=0.3, u_max=3.0),
    "clipped": CSTRParams(u_min=0.4, u_max=1.3),
    "k2-1.3-w2-0.13": CSTRParams(k2=1.3, w2=0.13),
}


def _staircase(values, n_each):
    return np.repeat(np.asarray(values, dtype=float), n_each)


def test_the_default_plant_gets_the_literal_presets():
    ss1 = NOMINAL.steady_states(1.0)[0]
    s = scenario("steps")
    assert (s.x0, s.u_prev, s.n_samples) == ((ss1.h, ss1.Cb), 1.0, 600)
    assert np.array_equal(s.reference, _staircase((21.4764, 19.5, 21.0, 18.5, 21.5, 20.0),
                                                  100))
    assert s.description == "setpoint steps 21.4764, 19.5, 21.0, 18.5, 21.5, 20.0 (20 s each)"

    w = NOMINAL.inputs_for_concentration(21.2)[0]
    s = scenario("near-peak")
    assert (s.x0, s.u_prev) == (tuple(NOMINAL.steady_states(w)[0].x), w)
    assert np.array_equal(s.reference, _staircase((21.2, 21.3, 21.4, 21.5, 21.6), 150))

    w = NOMINAL.inputs_for_concentration(21.0)[0]
    s = scenario("disturbance")
    assert (s.x0, s.u_prev, s.noise_std) == (tuple(NOMINAL.steady_states(w)[0].x), w, 0.02)
    assert s.cb1_steps == ((20.0, 24.6),) and s.w2_steps == ((60.0, 0.11),)
    assert np.array_equal(s.reference, np.full(600, 21.0))

    ss3 = NOMINAL.steady_states(3.0)[0]
    s = scenario("falling-branch")
    assert (s.x0, s.u_prev) == ((ss3.h, ss3.Cb), 3.0)
    assert np.array_equal(s.reference, _staircase((ss3.Cb, 20.0, 20.6, 20.3), 150))


@pytest.mark.parametrize("seed", [0, 3, 11])
def test_the_default_plant_gets_matlabs_random_reference(seed):
    s = scenario("matlab-demo", seed=seed)
    assert (s.x0, s.u_prev) == ((30.0, 22.0), 1.0)
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(3)[0])
    expected = random_staircase(600, 0.2, low=20.0, high=23.0, hold=20.0, rng=rng)
    assert np.array_equal(s.reference_signal(), expected)


@pytest.mark.parametrize("name", SCENARIOS)
@pytest.mark.parametrize("plant", [None, NOMINAL, CSTRParams(), CSTR(CSTRParams())])
def test_every_way_to_name_the_default_plant_gives_the_same_preset(name, plant):
    assert scenario(name, plant=plant, seed=2) == scenario(name, seed=2)


def test_default_mismatch_setpoints_are_the_literal_ones_on_the_default_plant():
    assert mismatch_scenario({"k1": 1.1}) == mismatch_scenario(
        {"k1": 1.1}, setpoints=MISMATCH_SETPOINTS)


def test_a_plant_next_to_the_default_gets_presets_next_to_the_literal_ones():
    near = CSTRParams(k1=1.0 + 1e-9, Cb1=24.9 * (1 + 1e-9))
    for name in ("steps", "near-peak", "disturbance", "falling-branch"):
        a, b = scenario(name), scenario(name, plant=near)
        assert np.allclose(a.reference, b.reference, rtol=0, atol=1e-6), name
        assert np.allclose(a.x0, b.x0, rtol=1e-6) and a.u_prev == pytest.approx(b.u_prev)


def _fraction(values, plant, branch):
    """Position on the branch: rising from Cb_ss(0), falling from Cb_ss(u_max), to the peak."""
    end = 0.0 if branch == "rising" else plant.params.u_max
    low, high = plant.steady_states(end)[0].Cb, plant.peak().Cb
    return (np.asarray(values) - low) / (high - low)


@pytest.mark.parametrize("params", [p for p in PLANTS.values() if p.u_max > 1.5],
                         ids=[n for n, p in PLANTS.items() if p.u_max > 1.5])
@pytest.mark.parametrize("branch", ["rising", "falling"])
def test_setpoints_keep_their_fraction_of_the_reachable_range(params, branch):
    values = (18.5, 19.8, 20.3, 21.0, 21.6, 23.0)
    moved = map_setpoints(values, params, branch=branch)
    assert np.allclose(_fraction(moved, CSTR(params), branch),
                       _fraction(values, NOMINAL, branch), rtol=0, atol=1e-12)


@pytest.mark.parametrize("params", PLANTS.values(), ids=PLANTS)
def test_reachable_range_is_the_branch_between_the_bound_and_the_peak(params):
    plant = CSTR(params)
    low, high = reachable_range(plant)
    peak = plant.peak()
    top = peak.Cb if peak.w1 <= params.u_max else plant.steady_states(params.u_max)[0].Cb
    assert (low, high) == (plant.steady_states(params.u_min)[0].Cb, top)
    if params.u_max > peak.w1:
        f_low, f_high = reachable_range(plant, "falling")
        assert f_low == plant.steady_states(params.u_max)[0].Cb and f_high == top


@pytest.mark.parametrize("params", PLANTS.values(), ids=PLANTS)
@pytest.mark.parametrize("name", ["steps", "near-peak", "disturbance", "falling-branch"])
def test_presets_fit_the_plant_they_run_on(params, name):
    plant = CSTR(params)
    if name == "falling-branch" and params.u_max <= plant.peak().w1:
        with pytest.raises(ValueError, match="leave out the falling branch"):
            scenario(name, plant=params)
        return
    s = scenario(name, plant=params)
    ref = s.reference_signal()
    # every setpoint can be held, also after the disturbance steps
    assert s.reachable(plant).all()
    # the run starts at rest on this plant, at its first setpoint
    assert np.allclose(plant.rhs(0.0, np.array(s.x0), s.u_prev), 0.0, atol=1e-9)
    assert s.x0[1] == pytest.approx(ref[0], abs=1e-4)
    peak = plant.peak().w1
    if name == "falling-branch":   # start and setpoints beyond the peak
        assert s.u_prev > peak
        assert all(max(plant.inputs_for_concentration(r)) > peak for r in ref)
    else:
        assert s.u_prev < peak
        # the same share of the branch as on the default plant, where the bounds allow
        share = _fraction(scenario(name).reference_signal(), NOMINAL, "rising")
        low, high = reachable_range(plant)
        branch_low, branch_high = plant.steady_states(0.0)[0].Cb, plant.peak().Cb
        unclipped = branch_low + share * (branch_high - branch_low)
        expected = np.clip(unclipped, low, high)
        assert np.allclose(ref, expected, rtol=0, atol=1e-5)


@pytest.mark.parametrize("params", PLANTS.values(), ids=PLANTS)
def test_disturbance_steps_are_the_same_factors_of_the_plant(params):
    s = scenario("disturbance", plant=params)
    ((t1, cb1),), ((t2, w2),) = s.cb1_steps, s.w2_steps
    assert (t1, t2) == (20.0, 60.0)
    assert cb1 / params.Cb1 == pytest.approx(24.6 / 24.9, rel=1e-12)
    assert w2 / params.w2 == pytest.approx(1.1, rel=1e-12)


@pytest.mark.parametrize("params", PLANTS.values(), ids=PLANTS)
def test_matlab_demo_keeps_its_place_around_the_peak(params):
    s = scenario("matlab-demo", plant=params, seed=1)
    low, high = map_setpoints((20.0, 23.0), params)
    ref = s.reference_signal()
    assert low <= ref.min() and ref.max() <= high
    assert s.x0 == (30.0, map_setpoints((22.0,), params)[0])
    # MATLAB's demo reaches above the peak; so does the mapped one, by the same share
    assert _fraction([high], CSTR(params), "rising") == pytest.approx(
        _fraction([23.0], NOMINAL, "rising"))


@pytest.mark.parametrize("params", PLANTS.values(), ids=PLANTS)
def test_mismatch_setpoints_move_with_the_nominal_plant(params):
    s = mismatch_scenario({"k1": 1.1}, plant=CSTR(params), hold=10.0)
    values = list(dict.fromkeys(s.reference))
    numbers = [v for v in MISMATCH_SETPOINTS if not isinstance(v, str)]
    moved = map_setpoints(numbers, params)
    assert [values[0], *values[2:]] == pytest.approx(list(moved))
    true_peak = s.true_plant(CSTR(params)).peak().Cb
    assert values[1] == pytest.approx(true_peak - 0.1)


@pytest.mark.parametrize("call, error, match", [
    (lambda: reachable_range(branch="up"), ValueError, r"`branch` must be one of"),
    (lambda: reachable_range(CSTRParams(u_min=2.0)), ValueError, r"leave out the rising"),
    (lambda: reachable_range(CSTRParams(u_max=1.0), "falling"), ValueError,
     r"leave out the falling"),
    (lambda: map_setpoints((21.0,), "plant"), TypeError, r"`plant` must be a CSTR"),
    (lambda: scenario("steps", plant=3), TypeError, r"`plant` must be a CSTR"),
    (lambda: scenario("falling-branch", plant=CSTRParams(u_max=1.2)), ValueError,
     r"leave out the falling"),
])
def test_mapping_errors(call, error, match):
    with pytest.raises(error, match=match):
        call()


def test_the_readme_quotes_the_example_plants_presets():
    readme = CSTRParams(Cb1=26.0, k1=1.2, w2=0.12)
    steps = scenario("steps", plant=readme)
    assert [round(v, 2) for v in dict.fromkeys(steps.reference)] == \
        [21.87, 19.86, 21.39, 18.84, 21.9, 20.37]
    assert (round(steps.x0[1], 2), round(steps.u_prev, 3)) == (21.87, 1.048)
    near = scenario("near-peak", plant=readme).reference
    assert (round(near[0], 2), round(near[-1], 2)) == (21.59, 22.0)
    peak = CSTR(readme).peak()
    assert (round(peak.Cb, 2), round(peak.w1, 2)) == (22.07, 1.46)


# ------------------------------------------------------------ closed loop on the plant
#: Parameter sets of the closed-loop checks (README's own plant and two others).
LOOP_PLANTS = {name: PLANTS[name] for name in ("readme", "p2", "p3")}


@pytest.mark.parametrize("params", LOOP_PLANTS.values(), ids=LOOP_PLANTS)
@pytest.mark.parametrize("name", ["steps", "near-peak", "disturbance", "falling-branch"])
def test_the_ideal_nmpc_settles_every_segment_of_the_plants_presets(params, name):
    """A controller that knows the plant holds every setpoint: the presets fit it."""
    plant = CSTR(params)
    result = run_closed_loop(plant, IdealNMPC(plant, NMPCConfig()), scenario(name, plant=params))
    m = result.metrics()
    assert m.n_unreachable == 0 and m.n_failed == 0
    if name in ("steps", "near-peak"):
        assert m.n_unsettled_reachable == 0 and m.max_abs_offset_reachable < 0.01
    elif name == "falling-branch":
        # 30-s holds against the slow level (time constant ~10 sqrt(h) = 155 s at h = 240):
        # the default plant itself ends its segments 0.0099 away; here up to 0.018
        assert m.max_abs_offset_reachable < 0.03


def test_the_literal_presets_do_not_fit_a_plant_with_a_lower_peak():
    """Why the presets move: p2 peaks at 21.11, below every literal near-peak setpoint."""
    params = PLANTS["p2"]
    literal = scenario("near-peak").with_changes(
        x0=tuple(CSTR(params).steady_states(scenario("near-peak").u_prev)[0].x))
    assert not literal.reachable(CSTR(params)).any()
    assert scenario("near-peak", plant=params).reachable(CSTR(params)).all()


def test_the_readme_quotes_the_fixed_input_alternative():
    """README: a fixed w1 would put near-peak's last setpoint 0.093 below the new peak."""
    readme = CSTR(CSTRParams(Cb1=26.0, k1=1.2, w2=0.12))
    w1 = NOMINAL.inputs_for_concentration(21.6)[0]
    assert round(NOMINAL.peak().Cb - 21.6, 3) == 0.066 and round(w1, 2) == 1.16
    assert round(readme.peak().Cb - readme.steady_states(w1)[0].Cb, 3) == 0.093
    moved = scenario("near-peak", plant=readme.params).reference[-1]
    assert readme.peak().Cb - moved == pytest.approx(0.066 * 22.067 / 21.666, abs=2e-3)
