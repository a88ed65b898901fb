"""The model's steady states against the plant's: the static map a controller leans on.

A model can free-run well on a test record and still come to rest at the wrong output on
an input held for long: the records' holds end before the model's errors in the slow
part of its dynamics show. A predictive controller that holds a setpoint relies on that
static map. :func:`check_steady_states` holds each input of a grid as a steady-state
experiment on the plant would: the model, started at the plant's steady state there, runs
free on the held input, is polished to its fixed point by Newton, and the point counts as
a rest only if it is stable (the roots of the linearised output recursion inside the unit
circle); it is compared with the plant's upper-branch steady state.
:func:`control_region_inputs` gives the grid a run checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cstrctl._validate import as_float_array

__all__ = ["GAIN_FLOOR", "HOLD_SAMPLES", "SteadyStateCheck", "check_steady_states",
           "control_region_inputs"]

#: Share of the steepest slope of the plant's map on the same branch (rising or falling)
#: below which an interval's gain sign is not judged: around the peak the plant's gain
#: passes through zero, and a model whose peak lies a grid step away has the other sign
#: there without being wrong in any way that matters.
GAIN_FLOOR = 0.1

#: Samples (at the model's sample time) each input is held in free run before Newton
#: polishes the model's output to its fixed point.
HOLD_SAMPLES = 300


@dataclass(frozen=True)
class SteadyStateCheck:
    """A model's steady states on a grid of constant inputs beside the plant's.

    Parameters
    ----------
    u : ndarray, shape (n,)
        Constant inputs (l/s), increasing.
    plant : ndarray, shape (n,)
        The plant's upper-branch steady-state output at each input.
    model : ndarray, shape (n,)
        The model's stable steady state reached from the plant's (NaN: none stable).
    """

    u: np.ndarray
    plant: np.ndarray
    model: np.ndarray

    @property
    def errors(self):
        """``model - plant`` at each input (NaN where the model has no steady state)."""
        return self.model - self.plant

    @property
    def max_error(self):
        """Largest ``|model - plant|`` over the inputs with a model steady state (NaN if
        none has one)."""
        finite = np.isfinite(self.model)
        return float(np.max(np.abs(self.errors[finite]))) if finite.any() else float("nan")

    @property
    def missing(self):
        """The inputs at which the model has no stable steady state."""
        return self.u[~np.isfinite(self.model)]

    @property
    def wrong_sign(self):
        """``(u_a, u_b)`` ranges of adjoining grid intervals over which the slope of the
        model's map has the other sign than the plant's (intervals where the plant's slope
        is below :data:`GAIN_FLOOR` of its steepest on the same branch are not judged)."""
        du = np.diff(self.u)
        plant_slope = np.diff(self.plant) / du
        model_slope = np.diff(self.model) / du
        judged = np.zeros(plant_slope.size, dtype=bool)
        for branch in (plant_slope > 0, plant_slope < 0):   # the floor per branch
            steepest = np.max(np.abs(plant_slope[branch]), initial=0.0)
            judged |= branch & (np.abs(plant_slope) >= GAIN_FLOOR * steepest)
        bad = judged & np.isfinite(model_slope) & (np.sign(model_slope) != np.sign(plant_slope))
        ranges = []
        for i in np.flatnonzero(bad):
            if ranges and ranges[-1][1] == self.u[i]:   # adjoining: one range
                ranges[-1] = (ranges[-1][0], float(self.u[i + 1]))
            else:
                ranges.append((float(self.u[i]), float(self.u[i + 1])))
        return ranges

    @property
    def verdict(self):
        """``'passed'``, or ``'failed'`` when an input has no model steady state or a range
        has the wrong gain sign."""
        return "failed" if self.missing.size or self.wrong_sign else "passed"

    def problems(self):
        """What is wrong, one phrase each (empty when the check passed).

        Returns
        -------
        list of str
        """
        out = [f"its steady-state gain has the wrong sign on w1 in "
               f"[{a:.2f}, {b:.2f}] l/s" for a, b in self.wrong_sign]
        if self.missing.size:
            out.append(f"no stable steady state at {self.missing.size} of {self.u.size} "
                       f"inputs (w1 {self.missing.min():.2f} to {self.missing.max():.2f} "
                       "l/s)")
        return out

    def to_dict(self):
        """JSON-serialisable dict: the grid's range and size, the errors and the verdict.

        Returns
        -------
        dict
        """
        finite = float(self.max_error) if np.isfinite(self.max_error) else None
        return {"u_min": float(self.u[0]), "u_max": float(self.u[-1]),
                "n_inputs": int(self.u.size), "max_abs_error": finite,
                "n_missing": int(self.missing.size),
                "wrong_sign": [list(r) for r in self.wrong_sign], "verdict": self.verdict}


def check_steady_states(model, plant, u_grid):
    """The model's stable steady states against the plant's on constant inputs.

    Parameters
    ----------
    model : NARXModel or compatible
        A model with the validation's contract (``max_lag_``, ``simulate``) and the
        NNMPC's (``n_output_lags``, ``predict_horizon``).
    plant : CSTR
        The plant (its upper-branch steady state at each input).
    u_grid : array_like, shape (n,)
        Constant inputs (l/s), increasing, at least two.

    Returns
    -------
    SteadyStateCheck
        NaN for the model at an input where its held free run, from the plant's steady
        state there, does not end near a stable fixed point (it diverges, oscillates or
        limit-cycles).

    Raises
    ------
    ValueError
        If `u_grid` has fewer than two inputs or is not increasing.

    Examples
    --------
    >>> from cstrctl import CSTR
    >>> class Exact:  # a model that rests where the plant does: y(k+1) = Cb_ss(u)
    ...     n_output_lags, n_input_lags, input_delay, max_lag_ = 1, 1, 0, 1
    ...     def predict_horizon(self, y_past, u_past, u_future):
    ...         y = [CSTR().steady_states(u)[0].Cb for u in u_future]
    ...         return np.array(y), np.zeros((len(y), len(y)))
    ...     def simulate(self, u, y_init):
    ...         return np.r_[y_init, [CSTR().steady_states(w)[0].Cb for w in u[1:]]]
    >>> check = check_steady_states(Exact(), CSTR(), np.linspace(0.5, 3.0, 6))
    >>> check.verdict, round(check.max_error, 9)
    ('passed', 0.0)
    """
    u = as_float_array("u_grid", u_grid, shape=(None,))
    if u.size < 2 or np.any(np.diff(u) <= 0):
        raise ValueError(f"`u_grid` must hold at least two increasing inputs; got {u}.")
    plant_ss = np.array([plant.steady_states(float(w))[0].Cb for w in u])
    model_ss = np.array([_rest(model, float(w), float(y)) for w, y in zip(u, plant_ss,
                                                                           strict=True)])
    return SteadyStateCheck(u=u, plant=plant_ss, model=model_ss)


def control_region_inputs(plant, lowest, n_inputs=41):
    """Evenly spaced inputs over which the plant rests at or above `lowest` (both branches).

    Parameters
    ----------
    plant : CSTR
        The plant.
    lowest : float
        The lowest output of the region (mol/l), e.g. the lowest setpoint.
    n_inputs : int, default=41
        Inputs of the grid.

    Returns
    -------
    ndarray, shape (n_inputs,) or None
        From the input where the rising branch reaches `lowest` (or ``u_min``) to the one
        where the falling branch comes down to it (or ``u_max``); None when the plant
        rests below `lowest` at every input within its bounds.
    """
    p = plant.params
    peak = plant.peak().w1
    top = min(max(peak, p.u_min), p.u_max)   # the highest steady state within the bounds
    if plant.steady_states(top)[0].Cb < lowest:
        return None
    crossings = plant.inputs_for_concentration(lowest)
    low = max([w for w in crossings if w <= top], default=p.u_min)
    high = min([w for w in crossings if w >= top], default=p.u_max)
    return np.linspace(low, high, n_inputs)


def _rest(model, u, y_start):
    """Where `model` rests on the held input `u`, started at the output `y_start`, or NaN.

    A free run of :data:`HOLD_SAMPLES` samples, then Newton on ``f(y, ..., y; u) = y``
    from its last output, kept if that fixed point is stable.
    """
    # here, not at the top: cstrctl.narx imports scikit-learn, which the validation
    # package does not need to be imported
    from cstrctl.narx._steady import fixed_point

    m = int(model.max_lag_)
    with np.errstate(all="ignore"):
        run = np.asarray(model.simulate(np.full(m + HOLD_SAMPLES, u), np.full(m, y_start)))
    if not np.isfinite(run[-1]):
        return float("nan")
    y = fixed_point(model, u, float(run[-1]), rel_step=1e-6)
    return y if np.isfinite(y) and _stable(model, u, y) else float("nan")


def _stable(model, u, y):
    """Whether the fixed point `y` is stable: the roots of ``z**na - sum_i a_i z**(na-i)``,
    ``a_i`` the partial derivative of the one-step map by the output ``i`` samples back,
    inside the unit circle."""
    from cstrctl.narx._steady import one_step

    na = int(model.n_output_lags)
    h = 1e-6 * max(1.0, abs(y))
    base = one_step(model, np.full(na, y), u)
    partials = []
    for i in range(1, na + 1):   # y_past holds the most recent output last
        past = np.full(na, y)
        past[-i] += h
        partials.append((one_step(model, past, u) - base) / h)
    roots = np.roots([1.0, *(-a for a in partials)])
    return bool(np.all(np.isfinite(partials)) and np.max(np.abs(roots)) < 1.0)
