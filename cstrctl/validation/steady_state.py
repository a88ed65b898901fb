"""The model's steady states against the plant's: the static map a controller leans on.

A model can free-run well on a test record and still come to rest at the wrong output on
an input held for long: the records' holds end before the model's errors in the slow
part of its dynamics show. A predictive controller that holds a setpoint relies on that
static map (its offset-free estimate absorbs an error in the level of the map, not one
in the sign of its slope: with the gain's sign wrong, the controller moves the input the
wrong way). :func:`check_steady_states` compares, on a grid of constant inputs, the
model's stable steady state (:func:`cstrctl.narx._steady.model_steady_state_map`, Newton
from the plant's steady state) with the plant's upper-branch steady state, as a
steady-state experiment on the plant would give them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cstrctl._validate import as_float_array

__all__ = ["GAIN_FLOOR", "SteadyStateCheck", "check_steady_states"]

#: Share of the plant's steepest slope on the grid below which an interval's gain sign is
#: not judged (near the peak the plant's gain passes through zero, and a model whose peak
#: lies a grid step away has the other sign there without being wrong in any way that
#: matters).
GAIN_FLOOR = 0.1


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
        is below :data:`GAIN_FLOOR` of its steepest on the grid are not judged)."""
        du = np.diff(self.u)
        plant_slope = np.diff(self.plant) / du
        model_slope = np.diff(self.model) / du
        judged = np.abs(plant_slope) >= GAIN_FLOOR * np.max(np.abs(plant_slope), initial=0.0)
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
        A model with ``predict_horizon`` and the lags of the NNMPC contract.
    plant : CSTR
        The plant (its upper-branch steady state at each input).
    u_grid : array_like, shape (n,)
        Constant inputs (l/s), increasing, at least two.

    Returns
    -------
    SteadyStateCheck

    Raises
    ------
    ValueError
        If `u_grid` has fewer than two inputs or is not increasing.

    Examples
    --------
    >>> from cstrctl import CSTR
    >>> class Exact:  # a model that rests where the plant does: y(k+1) = Cb_ss(u)
    ...     n_output_lags, n_input_lags, input_delay = 1, 1, 0
    ...     def predict_horizon(self, y_past, u_past, u_future):
    ...         y = [CSTR().steady_states(u)[0].Cb for u in u_future]
    ...         return np.array(y), np.zeros((len(y), len(y)))
    >>> check = check_steady_states(Exact(), CSTR(), np.linspace(0.5, 3.0, 6))
    >>> check.verdict, round(check.max_error, 9)
    ('passed', 0.0)
    """
    # here, not at the top: cstrctl.narx imports scikit-learn, which the validation
    # package does not need to be imported
    from cstrctl.narx._steady import model_steady_state_map

    u = as_float_array("u_grid", u_grid, shape=(None,))
    if u.size < 2 or np.any(np.diff(u) <= 0):
        raise ValueError(f"`u_grid` must hold at least two increasing inputs; got {u}.")
    plant_ss = np.array([plant.steady_states(float(w))[0].Cb for w in u])
    # each input solved from the plant's own steady state there: where the model rests
    # when the plant it predicts is at rest (no continuation across a hole in its map)
    model_ss = np.array([model_steady_state_map(model, u[i:i + 1], plant_ss[i])[0]
                         for i in range(u.size)])
    return SteadyStateCheck(u=u, plant=plant_ss, model=model_ss)
