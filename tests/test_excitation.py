"""Tests of cstrctl.excitation: reproducibility per seed, bounds, hold lengths, shapes."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from cstrctl import excitation
from cstrctl.excitation import aprbs, piecewise_constant, prbs, random_staircase, random_steps

DT = 0.2


def runs(signal):
    """Run-length encoding: (values, lengths) of the constant stretches."""
    change = np.flatnonzero(np.diff(signal)) + 1
    bounds = np.concatenate([[0], change, [signal.size]])
    return signal[bounds[:-1]], np.diff(bounds)


SEEDED = {
    "random_steps": lambda rng: random_steps(2000, DT, rng=rng),
    "aprbs": lambda rng: aprbs(2000, DT, rng=rng),
    "aprbs_levels": lambda rng: aprbs(2000, DT, n_levels=5, rng=rng),
    "prbs": lambda rng: prbs(2000, DT, rng=rng),
    "random_staircase": lambda rng: random_staircase(2000, DT, rng=rng),
}


@pytest.mark.parametrize("name", SEEDED)
class TestReproducible:
    def test_same_seed_same_signal_bit_for_bit(self, name):
        make = SEEDED[name]
        a, b = make(123), make(123)
        assert a.dtype == np.float64 and a.shape == (2000,)
        assert a.tobytes() == b.tobytes()

    def test_generator_accepted_and_equivalent_to_seed(self, name):
        make = SEEDED[name]
        from_gen = make(np.random.default_rng(123))
        assert from_gen.tobytes() == make(123).tobytes()
        assert make(np.random.default_rng(5)).tobytes() == make(np.random.default_rng(5)).tobytes()

    def test_other_seed_other_signal(self, name):
        make = SEEDED[name]
        assert not np.array_equal(make(1), make(2))

    def test_generator_state_advances(self, name):
        make = SEEDED[name]
        rng = np.random.default_rng(9)
        assert not np.array_equal(make(rng), make(rng))


class TestRandomSteps:
    @pytest.fixture(scope="class")
    def signal(self):
        return random_steps(100_000, DT, rng=0)

    def test_levels_within_bounds(self, signal):
        assert signal.shape == (100_000,)
        assert signal.min() >= 0.0 and signal.max() <= 4.0

    def test_hold_lengths_within_5_to_20_s(self, signal):
        _, lengths = runs(signal)
        held = lengths[:-1] * DT  # the last hold is cut by the end of the record
        assert held.min() >= 5.0 - 1e-9 and held.max() <= 20.0 + 1e-9
        assert lengths[-1] * DT <= 20.0 + 1e-9

    def test_levels_and_holds_are_uniform(self, signal):
        # Kolmogorov-Smirnov with a fixed seed: deterministic, and a false alarm at
        # p < 1e-3 would have probability 1e-3 for a correct generator.
        levels, lengths = runs(signal)
        assert stats.kstest(levels, stats.uniform(0, 4).cdf).pvalue > 1e-3
        # durations are rounded to whole samples: compare the discrete distribution
        counts = np.bincount(lengths[:-1], minlength=101)[25:101]
        expected = np.full(76, 1 / 75)
        expected[[0, -1]] = 1 / 150  # the two end bins get half a sample each
        expected *= counts.sum()
        assert stats.chisquare(counts, expected).pvalue > 1e-3
        assert lengths[:-1].mean() * DT == pytest.approx(12.5, rel=0.02)

    def test_custom_bounds_and_holds(self):
        u = random_steps(3000, 0.1, u_min=1.0, u_max=1.5, hold_min=1.0, hold_max=2.0, rng=3)
        levels, lengths = runs(u)
        assert levels.min() >= 1.0 and levels.max() <= 1.5
        assert np.all((lengths[:-1] >= 10) & (lengths[:-1] <= 20))

    @pytest.mark.parametrize(("n", "dt", "hold_min", "hold_max"), [
        (1, 0.2, 5.0, 20.0),
        (7, 0.2, 5.0, 20.0),
        (1000, 0.4, 5.0, 5.0),     # 12.5 samples rounds down to 12
        (1000, 0.3, 5.05, 5.05),
        (500, 0.2, 1e-12, 1e-12),  # a hold shorter than dt lasts one sample
        (8000, 0.2, 20.0, 20.0),
    ])
    def test_always_exactly_n_samples(self, n, dt, hold_min, hold_max):
        for seed in range(3):
            u = random_steps(n, dt, hold_min=hold_min, hold_max=hold_max, rng=seed)
            assert u.shape == (n,)
            assert np.all(np.isfinite(u))

    def test_hold_below_dt_means_a_new_level_every_sample(self):
        u = random_steps(500, 0.2, hold_min=1e-12, hold_max=1e-12, rng=0)
        assert np.all(np.diff(u) != 0)


class TestPRBS:
    def test_two_levels(self):
        u = prbs(5000, DT, u_min=0.5, u_max=3.5, rng=1)
        assert set(np.unique(u)) == {0.5, 3.5}

    def test_clock_sets_minimum_hold(self):
        u = prbs(5000, DT, clock=1.0, rng=1)
        _, lengths = runs(u)
        assert np.all(lengths[:-1] % 5 == 0)
        assert lengths[:-1].min() == 5

    def test_maximum_length_sequence_properties(self):
        # clock = dt: one sample per bit; period 2**n - 1 with 2**(n-1) ones
        n_bits = 6
        period = 2**n_bits - 1
        u = prbs(3 * period, DT, clock=DT, n_bits=n_bits, rng=4)
        one_period = u[:period]
        assert np.count_nonzero(one_period == 4.0) == 2 ** (n_bits - 1)
        np.testing.assert_array_equal(u[period:2 * period], one_period)
        # two-valued autocorrelation of a maximum-length sequence
        s = np.where(one_period > 0, 1.0, -1.0)
        corr = np.array([np.dot(s, np.roll(s, k)) for k in range(1, period)])
        np.testing.assert_array_equal(corr, -1.0)

    def test_seed_picks_the_phase(self):
        a, b = prbs(500, DT, clock=DT, n_bits=8, rng=1), prbs(500, DT, clock=DT, n_bits=8, rng=2)
        assert not np.array_equal(a, b)


class TestAPRBS:
    def test_continuous_levels_within_bounds(self):
        u = aprbs(5000, DT, u_min=0.5, u_max=3.0, rng=2)
        levels, lengths = runs(u)
        assert u.min() >= 0.5 and u.max() <= 3.0
        assert np.unique(levels).size == levels.size  # fresh amplitude every hold
        assert np.all((lengths[:-1] >= 5) & (lengths[:-1] <= 50))

    @pytest.mark.parametrize("n_levels", [2, 3, 5, 9])
    def test_multilevel(self, n_levels):
        u = aprbs(20_000, DT, u_min=0.0, u_max=4.0, n_levels=n_levels, rng=3)
        allowed = np.linspace(0.0, 4.0, n_levels)
        np.testing.assert_array_equal(np.unique(u), allowed)


class TestPiecewiseConstant:
    def test_example(self):
        np.testing.assert_array_equal(piecewise_constant([1.0, 2.0], [0.4, 0.6], 0.2),
                                      [1.0, 1.0, 2.0, 2.0, 2.0])

    def test_scalar_hold(self):
        r = piecewise_constant([21.4764, 19.5, 21.0, 18.5, 21.5, 20.0], 20.0, 0.2)
        assert r.shape == (600,)
        values, lengths = runs(r)
        np.testing.assert_array_equal(values, [21.4764, 19.5, 21.0, 18.5, 21.5, 20.0])
        np.testing.assert_array_equal(lengths, 100)

    def test_float_hold_that_is_a_whole_number_of_samples(self):
        # 0.6 / 0.2 = 2.9999999999999996 in floating point
        assert piecewise_constant([1.0], 0.6, 0.2).shape == (3,)
        assert piecewise_constant([1.0, 2.0], [0.3, 0.7], 0.1).shape == (10,)


class TestRandomStaircase:
    def test_shape_levels_and_holds(self):
        r = random_staircase(600, DT, rng=0)
        values, lengths = runs(r)
        assert r.shape == (600,)
        assert r.min() >= 20.0 and r.max() <= 23.0
        np.testing.assert_array_equal(lengths, 100)
        assert values.size == 6

    def test_partial_last_level(self):
        r = random_staircase(250, DT, low=1.0, high=2.0, hold=10.0, rng=5)
        _, lengths = runs(r)
        np.testing.assert_array_equal(lengths, [50, 50, 50, 50, 50])
        assert r.min() >= 1.0 and r.max() <= 2.0


def test_all_exports_exist():
    for name in excitation.__all__:
        assert callable(getattr(excitation, name))


NAN = float("nan")
ERRORS = [
    (lambda: random_steps(0, DT), ValueError, "`n_samples`"),
    (lambda: random_steps(-5, DT), ValueError, "`n_samples`"),
    (lambda: random_steps(10.5, DT), TypeError, "`n_samples`"),
    (lambda: random_steps(10, 0.0), ValueError, "`dt`"),
    (lambda: random_steps(10, -0.2), ValueError, "`dt`"),
    (lambda: random_steps(10, NAN), ValueError, "`dt`"),
    (lambda: random_steps(10, DT, u_min=4.0, u_max=0.0), ValueError, "`u_min`.*`u_max`"),
    (lambda: random_steps(10, DT, u_min=1.0, u_max=1.0), ValueError, "`u_min`.*`u_max`"),
    (lambda: random_steps(10, DT, u_max=NAN), ValueError, "`u_min`.*`u_max`"),
    (lambda: random_steps(10, DT, u_min="0"), TypeError, "`u_min` must be a real number"),
    (lambda: random_steps(10, DT, u_max=None), TypeError, "`u_max` must be a real number"),
    (lambda: random_staircase(10, DT, low=[20.0]), TypeError, "`low` must be a real number"),
    (lambda: random_steps(10, DT, hold_min=20.0, hold_max=5.0), ValueError, "`hold_min`"),
    (lambda: random_steps(10, DT, hold_min=0.0), ValueError, "`hold_min`"),
    (lambda: random_steps(10, DT, hold_max=-1.0), ValueError, "`hold_max`"),
    (lambda: random_steps(10, DT, rng="seed"), TypeError, "`rng`"),
    (lambda: random_steps(10, DT, rng=1.5), TypeError, "`rng`"),
    (lambda: random_steps(10, DT, seed=1), TypeError, "seed"),
    (lambda: random_steps(10, DT, 0.0, 4.0), TypeError, "positional"),
    (lambda: aprbs(10, DT, n_levels=1), ValueError, "`n_levels`"),
    (lambda: aprbs(10, DT, n_levels=2.5), TypeError, "`n_levels`"),
    (lambda: aprbs(10, DT, u_min=3.0, u_max=2.0), ValueError, "`u_min`"),
    (lambda: aprbs(10, DT, hold_min=5.0, hold_max=1.0), ValueError, "`hold_min`"),
    (lambda: aprbs(10, DT, levels=3), TypeError, "levels"),
    (lambda: prbs(10, DT, clock=0.0), ValueError, "`clock`"),
    (lambda: prbs(10, DT, n_bits=1), ValueError, "`n_bits`"),
    (lambda: prbs(10, DT, n_bits=33), ValueError, "`n_bits` must be an integer <= 32"),
    (lambda: prbs(10, DT, u_min=4.0, u_max=0.0), ValueError, "`u_min`"),
    (lambda: prbs(10, -DT), ValueError, "`dt`"),
    (lambda: prbs(10, DT, rng=[1]), TypeError, "`rng`"),
    (lambda: piecewise_constant([], 1.0, DT), ValueError, "`values`"),
    (lambda: piecewise_constant([[1.0, 2.0]], 1.0, DT), ValueError, "`values` must have shape"),
    (lambda: piecewise_constant([1.0, NAN], 1.0, DT), ValueError, "`values` must be finite"),
    (lambda: piecewise_constant([1.0, 2.0], [1.0, NAN], DT), ValueError, "`hold`"),
    (lambda: piecewise_constant([1.0, 2.0], [1.0, -1.0], DT), ValueError, "`hold`"),
    (lambda: piecewise_constant([1.0, 2.0], 0.0, DT), ValueError, "`hold`"),
    (lambda: piecewise_constant([1.0, 2.0], 0.3, DT), ValueError, "`hold` must be whole"),
    (lambda: piecewise_constant([1.0, 2.0, 3.0], [1.0, 2.0], DT), ValueError, "`hold`"),
    (lambda: piecewise_constant([1.0], 1.0, 0.0), ValueError, "`dt`"),
    (lambda: piecewise_constant([1.0], 1.0, -DT), ValueError, "`dt`"),
    (lambda: random_staircase(10, DT, low=23.0, high=20.0), ValueError, "`low`.*`high`"),
    (lambda: random_staircase(10, DT, hold=0.0), ValueError, "`hold`"),
    (lambda: random_staircase(0, DT), ValueError, "`n_samples`"),
    (lambda: random_staircase(10, DT, rng="x"), TypeError, "`rng`"),
]


@pytest.mark.parametrize(("call", "exc", "match"), ERRORS)
def test_errors(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


# --------------------------------------------------------------------------- properties


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 3000), dt=st.floats(0.01, 2.0),
       hold_min=st.floats(1e-6, 30.0), extra=st.floats(0.0, 30.0), seed=st.integers(0, 2**32))
def test_random_steps_length_bounds_and_holds(n, dt, hold_min, extra, seed):
    hold_max = hold_min + extra
    u = random_steps(n, dt, u_min=0.5, u_max=3.5, hold_min=hold_min, hold_max=hold_max,
                     rng=seed)
    assert u.shape == (n,)
    assert u.min() >= 0.5 and u.max() <= 3.5
    _, lengths = runs(u)
    # holds are rounded to whole samples (at least one): within half a sample of the range;
    # equal neighbouring levels would merge two holds, which has probability zero here
    low = max(round(hold_min / dt), 1)
    high = max(round(hold_max / dt), 1)
    assert np.all((lengths[:-1] >= low) & (lengths[:-1] <= high))
    assert lengths[-1] <= high
