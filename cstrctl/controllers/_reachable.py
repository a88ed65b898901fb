"""Safe near the peak: the setpoint limited to the reachable maximum a controller estimates.

The concentration ``Cb`` of the CSTR has a maximum over the feed ``w1`` (the peak of its
steady-state map); beyond it the steady-state gain changes sign. A short prediction horizon
sees only the fast, positive part of the response, so a controller asked for more than the
plant can hold pushes ``w1`` to its bound and runs onto the falling branch, where its
positive-gain feedback keeps it pinned even at the next reachable setpoint (docs/design.md
section 3, the mismatch scenarios).

:class:`PeakGuard` keeps the controller's own steady-state map ``u -> y_ss(u)`` (the
nominal plant's for the linear and the ideal MPC, the NARX model's for the NNMPC) and an
offset, the controller's estimate of how far the plant's map lies from it at the current
input (its output-disturbance estimate). Its reachable maximum is the map's peak plus that
offset minus a margin; a setpoint above it is limited to it, and while it is limited the
input is kept at or below the map's peak input, so the controller holds the plant near the
peak instead of running past it.
"""

from __future__ import annotations

import warnings
import weakref

import numpy as np

from cstrctl.controllers._rk4 import rk4_sample
from cstrctl.narx._steady import model_steady_state_map
from cstrctl.plant import SteadyStateMap

__all__ = ["EVIDENCE_ERROR", "EVIDENCE_WINDOW", "INPUT_LAG_TIME", "MODEL_MAP_START",
           "MODEL_OFFSET_TIME", "PEAK_INPUT_BAND", "PLANT_OFFSET_TIME", "ParallelPlantOffset",
           "PeakEvidence", "PeakGuard", "ReachabilityWarning", "model_steady_state_map",
           "plant_peak_guard"]

#: Inputs of the NARX model's steady-state map: 0 to 4 l/s in steps of 0.1.
MODEL_MAP_POINTS = 41

#: The nominal operating point ``(w1, Cb)`` (l/s, mol/l) whose branch of the NARX model's
#: map the NNMPC guards (the plant's steady state at ``w1 = 1`` is 21.48).
MODEL_MAP_START = (1.0, 21.5)

#: Time constants (s) of the filters of the offset estimates: none on the NNMPC's
#: disturbance estimate (already filtered by its Kalman gain); the nominal plant
#: simulated in parallel is exact in transients, so its offset is only smoothed against
#: measurement noise.
MODEL_OFFSET_TIME = 0.0
PLANT_OFFSET_TIME = 2.0

#: The NNMPC's disturbance estimate also carries the model's transient errors (its
#: short-horizon gain is off by up to a factor 2), which would limit reachable setpoints
#: after a step: its guard engages only once the input, lagged by :data:`INPUT_LAG_TIME`
#: (s, about the level's time constant), is within :data:`PEAK_INPUT_BAND` (l/s) of the
#: model's peak input or beyond it, where the sign of the steady-state gain is in question.
INPUT_LAG_TIME = 50.0
PEAK_INPUT_BAND = 0.2

#: The evidence of :class:`PeakEvidence`: over :data:`EVIDENCE_WINDOW` seconds the
#: output (filtered with :data:`EVIDENCE_FILTER_TIME`) stayed more than
#: :data:`EVIDENCE_ERROR` below the setpoint and rose less than :data:`EVIDENCE_RISE`
#: while the input rose by :data:`EVIDENCE_PUSH` or more (or sat on its upper bound).
EVIDENCE_WINDOW = 20.0
EVIDENCE_FILTER_TIME = 4.0
EVIDENCE_ERROR = 0.05
EVIDENCE_RISE = 0.01
EVIDENCE_PUSH = 0.05

#: Points of the nominal plant's steady-state map of the linear and the ideal MPC.
PLANT_MAP_POINTS = 81

# the NARX maps already computed, per model object (a solve per input costs tens of ms)
_MODEL_MAPS = weakref.WeakKeyDictionary()


class ReachabilityWarning(UserWarning):
    """A setpoint above the reachable maximum a controller estimates was limited to it."""


class PeakGuard:
    """The setpoint limited to a steady-state map's peak plus an estimated offset.

    Parameters
    ----------
    u_grid : ndarray, shape (n,)
        Inputs of the map, increasing.
    y_grid : ndarray, shape (n,)
        Steady-state outputs at `u_grid`.
    margin : float
        Distance kept below the estimated reachable maximum (mol/l).
    dt : float, default=0.2
        Sample time (s).
    offset_time : float, default=0.0
        Time constant (s) of the first-order filter of the offset estimates (0: none);
        the filter starts at the first estimate of a run.
    u_start : float, optional
        The operating input whose branch is guarded: the peak is the local maximum the
        map climbs to from the grid point nearest it (a NARX model's map can have a
        spurious maximum far outside its data: the control model's has one at
        ``u = 0``). By default the map's largest output.

    Attributes
    ----------
    u_peak, y_peak : float
        Input and output of the map's peak.
    limit : float
        The last reachable maximum used (``inf`` before the first step).
    offset : float
        The filtered offset (NaN before the first step).
    n_limited : int
        Steps whose setpoint was limited since the last :meth:`reset`.
    """

    def __init__(self, u_grid, y_grid, margin, *, dt=0.2, offset_time=0.0, u_start=None):
        self.alpha = 1.0 if offset_time <= 0.0 else 1.0 - float(np.exp(-dt / offset_time))
        self.offset = float("nan")
        self.u_grid = np.asarray(u_grid, dtype=float)
        self.y_grid = np.asarray(y_grid, dtype=float)
        i = _branch_peak(self.y_grid, None if u_start is None
                         else int(np.argmin(np.abs(self.u_grid - u_start))))
        self.u_peak = float(self.u_grid[i])
        self.y_peak = float(self.y_grid[i])
        self.margin = float(margin)
        self.limit = float("inf")
        self.n_limited = 0

    @classmethod
    def from_plant(cls, plant, margin, **kwargs):
        """The guard on the upper branch of a plant's steady-state map.

        Parameters
        ----------
        plant : CSTR
            The (nominal) plant.
        margin : float
            Distance kept below the estimated reachable maximum (mol/l).
        **kwargs
            ``dt`` and ``offset_time`` of :class:`PeakGuard`.

        Returns
        -------
        PeakGuard
        """
        m = SteadyStateMap.from_plant(plant, n_points=PLANT_MAP_POINTS)
        u = np.append(m.w1, m.peak.w1)
        y = np.append(m.Cb[:, 0], m.peak.Cb)
        order = np.argsort(u)
        return cls(u[order], y[order], margin, **kwargs)

    @classmethod
    def from_model(cls, model, u_min, u_max, y_start, margin, **kwargs):
        """The guard on a NARX model's steady-state map (:func:`model_steady_state_map`).

        Parameters
        ----------
        model : NARXModel or compatible
            The prediction model.
        u_min, u_max : float
            Input range of the map.
        y_start : float
            Output the first steady-state solve starts from.
        margin : float
            Distance kept below the estimated reachable maximum (mol/l).
        **kwargs
            ``dt``, ``offset_time`` and ``u_start`` of :class:`PeakGuard`.

        Returns
        -------
        PeakGuard or None
            None when the model has fewer than two stable steady states on the range (no
            map to guard by).
        """
        key = (float(u_min), float(u_max))
        try:
            maps = _MODEL_MAPS.setdefault(model, {})
        except TypeError:       # a model that cannot be weakly referenced: no cache
            maps = {}
        if key not in maps:
            u = np.linspace(u_min, u_max, MODEL_MAP_POINTS)
            maps[key] = (u, model_steady_state_map(model, u, y_start))
        u, y = maps[key]
        ok = np.isfinite(y)
        if ok.sum() < 2:
            return None
        return cls(u[ok], y[ok], margin, **kwargs)

    def reset(self):
        """Start a run: no limit yet, no offset, no limited step counted."""
        self.limit = float("inf")
        self.offset = float("nan")
        self.n_limited = 0

    def steady_state(self, u):
        """The map's steady-state output at the input `u` (interpolated).

        Parameters
        ----------
        u : float
            Input.

        Returns
        -------
        float
        """
        return float(np.interp(u, self.u_grid, self.y_grid))

    def apply(self, r, offset, engaged=True):
        """Limit the setpoint (or its preview) to the reachable maximum.

        Parameters
        ----------
        r : float or ndarray, shape (N2,)
            Setpoint or preview.
        offset : float
            Estimated offset of the plant's map from the guard's at the current input
            (filtered here with ``offset_time``; the larger of it and the filtered one
            is used).
        engaged : bool, default=True
            False: the setpoint is left as it is (the offset filter still runs).

        Returns
        -------
        r : float or ndarray
            The setpoint, limited to ``y_peak + offset - margin``.
        u_cap : float or None
            :attr:`u_peak` when the setpoint was limited (the largest input to plan),
            else None.
        """
        offset = float(offset)
        if np.isnan(self.offset):
            self.offset = offset
        else:
            self.offset += self.alpha * (offset - self.offset)
        # the larger of the current and the averaged offset: a setpoint is limited only
        # when both put it above the maximum (neither a transient nor a lag limits it)
        offset = max(offset, self.offset)
        self.limit = self.y_peak + offset - self.margin if engaged else float("inf")
        if np.max(r) <= self.limit:
            return r, None
        self.n_limited += 1
        if self.n_limited == 1:
            warnings.warn(f"setpoint {float(np.max(r)):.4g} is above the reachable maximum "
                          f"{self.limit:.4g} the controller estimates (its steady-state "
                          f"map's peak {self.y_peak:.4g} at u = {self.u_peak:.3g}, offset "
                          f"{float(offset):+.3g}, margin {self.margin:g}): limited to it",
                          ReachabilityWarning, stacklevel=5)
        return np.minimum(r, self.limit), self.u_peak


def _branch_peak(y, start):
    """Index of the local maximum of `y` reached by climbing from index `start` (of the
    global maximum when `start` is None).

    The climb goes towards larger inputs when `y` does not fall there (the rising
    branch, whose peak lies above the operating input), else towards smaller ones, and
    keeps its direction: from a dip (a local minimum of a model's map) it climbs the
    rising branch, not a spurious maximum at small inputs.
    """
    if start is None:
        return int(np.argmax(y))
    step = 1 if start + 1 < y.size and y[start + 1] >= y[start] else -1
    i = start
    while 0 <= i + step < y.size and y[i + step] >= y[i]:     # over plateaus too
        i += step
    return i


class PeakEvidence:
    """Evidence from the loop's own data that it is at or past the peak of its plant.

    On the rising branch an offset-free controller that pushes the input up raises the
    output; at or past the peak it does not. The evidence is that, over the last
    ``window`` seconds at the same setpoint, the output (low-pass filtered against noise)
    stayed more than ``error`` below the setpoint and rose by less than ``rise`` while
    the input rose by ``push`` or more, or sat on its upper bound. Once seen it holds
    (latched) until the setpoint changes: a new setpoint is tracked freely, and the
    evidence must come again from the new segment's own data. A :class:`PeakGuard` gated
    by it limits only a setpoint the loop has shown it cannot reach by pushing, so a
    mismatch that raises the peak above the controller's estimate of it leaves the
    offset-free tracking of a reachable setpoint untouched (docs/design.md section 3).

    Parameters
    ----------
    dt : float
        Sample time (s).
    u_max : float
        Upper input bound.
    window : float, default=:data:`EVIDENCE_WINDOW`
        Length of the test (s).
    filter_time : float, default=:data:`EVIDENCE_FILTER_TIME`
        Time constant of the output's low-pass filter (s).
    error : float, default=:data:`EVIDENCE_ERROR`
        Smallest shortfall of the filtered output below the setpoint (mol/l).
    rise : float, default=:data:`EVIDENCE_RISE`
        Largest rise of the filtered output over the window that counts as a stall.
    push : float, default=:data:`EVIDENCE_PUSH`
        Smallest rise of the input over the window that counts as pushing.

    Attributes
    ----------
    latched : bool
        Whether the evidence was seen since the last setpoint change.
    n_latched : int
        Setpoint segments in which the evidence was seen, since the last :meth:`reset`.
    """

    def __init__(self, dt, u_max, *, window=EVIDENCE_WINDOW,
                 filter_time=EVIDENCE_FILTER_TIME, error=EVIDENCE_ERROR,
                 rise=EVIDENCE_RISE, push=EVIDENCE_PUSH):
        self.n = max(1, round(window / dt))
        self.alpha = 1.0 - float(np.exp(-dt / filter_time))
        self.u_top = float(u_max) - 1e-6 * max(1.0, abs(float(u_max)))
        self.error, self.rise, self.push = float(error), float(rise), float(push)
        self._y = np.zeros(self.n)
        self._u = np.zeros(self.n)
        self.reset()

    def reset(self):
        """Start a run: no evidence, no data."""
        self.latched = False
        self.n_latched = 0
        self._r = float("nan")
        self._yf = float("nan")
        self._count = 0

    def update(self, r, y, u):
        """Add one sample; returns whether the evidence is latched.

        Parameters
        ----------
        r : float
            The setpoint of this sample (the largest of a preview).
        y : float
            The measured output.
        u : float
            The input applied over the last sample.

        Returns
        -------
        bool
        """
        r, y, u = float(r), float(y), float(u)
        self._yf = y if np.isnan(self._yf) else self._yf + self.alpha * (y - self._yf)
        if r != self._r:            # a new segment: its own evidence, from its own data
            self._r = r
            self.latched = False
            self._count = 0
        i = self._count % self.n
        if self._count >= self.n and not self.latched:
            y_old, u_old = self._y[i], self._u[i]
            pushing = u - u_old >= self.push or u >= self.u_top
            if (pushing and r - self._yf > self.error and r - y_old > self.error
                    and self._yf - y_old < self.rise):
                self.latched = True
                self.n_latched += 1
        self._y[i], self._u[i] = self._yf, u
        self._count += 1
        return self.latched


def plant_peak_guard(plant, margin, dt, u_max):
    """The gated peak guard of a controller designed on the nominal `plant`.

    Parameters
    ----------
    plant : CSTR
        The nominal plant: its steady-state map, and the model simulated beside the loop
        for the plant's offset.
    margin : float or None
        The guard's margin (``peak_margin``); None: no guard.
    dt : float
        Sample time (s).
    u_max : float
        Upper input bound.

    Returns
    -------
    tuple
        ``(guard, evidence, offset)``: a :class:`PeakGuard` on the nominal map, the
        :class:`PeakEvidence` that gates it and the :class:`ParallelPlantOffset` that
        gives its offset; three None without a guard (nothing to simulate per step).
    """
    if margin is None:
        return None, None, None
    return (PeakGuard.from_plant(plant, margin, dt=dt, offset_time=PLANT_OFFSET_TIME),
            PeakEvidence(dt, u_max), ParallelPlantOffset(plant, dt))


class ParallelPlantOffset:
    """The plant's offset from a nominal plant simulated in parallel on the applied inputs.

    ``offset = y(k) - Cb_sim(k)``, with ``Cb_sim`` the nominal plant's concentration under
    the inputs applied so far (from its steady state for the input before the run), by
    RK4: the output-disturbance estimate of the nominal nonlinear model. Exact for the
    nominal plant, in transients too; under mismatch it is how far the plant's map lies
    from the nominal one at the current operating point once the transients have passed.

    Parameters
    ----------
    plant : CSTR
        The nominal plant.
    dt : float
        Sample time (s).
    substeps : int, default=4
        RK4 steps per sample.

    Attributes
    ----------
    x : ndarray, shape (2,)
        The simulated nominal state ``[h, Cb]`` (NaN until :meth:`reset`).
    """

    def __init__(self, plant, dt, substeps=4):
        self.plant = plant
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.x = np.full(2, np.nan)

    def reset(self, u0):
        """Start at the nominal plant's (upper) steady state for the input `u0`.

        Parameters
        ----------
        u0 : float
            The input applied before the run.
        """
        self.x = np.array(self.plant.steady_states(float(u0))[0].x, dtype=float)

    def update(self, u):
        """Simulate the nominal plant one sample with the applied input `u`.

        Parameters
        ----------
        u : float
            The input applied over the coming sample.
        """
        self.x = rk4_sample(self.plant, self.x, u, self.dt, self.substeps)

    def offset(self, y_measured):
        """The measurement minus the simulated nominal concentration.

        Parameters
        ----------
        y_measured : float
            The output measured at this sample.

        Returns
        -------
        float
        """
        return float(y_measured - self.x[1])
