"""Closed-loop simulation: plant + controller + reference + disturbances + noise, and metrics.

The runner knows only the :class:`~cstrctl.controllers.Controller` protocol. At each sample
``k`` it measures ``y(k) = Cb(k) + noise``, reads the current setpoint ``r(k)``, asks the
controller for ``u(k)`` and integrates the plant exactly over one sample with ``u(k)`` held
(``CSTR.step``). A disturbance step in ``Cb1`` or ``w2`` at time ``t`` changes the plant
from the first sample ``k`` with ``k dt >= t`` on.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cstrctl._validate import as_float_array, check_finite_positive, check_int
from cstrctl.controllers.base import Controller
from cstrctl.plant import CSTR

__all__ = [
    "SCENARIOS",
    "ClosedLoopMetrics",
    "ClosedLoopResult",
    "Scenario",
    "SegmentMetrics",
    "closed_loop_metrics",
    "run_closed_loop",
    "scenario",
]

#: Setpoints of the ``steps`` scenario, each held 20 s.
STEPS_SETPOINTS = (21.4764, 19.5, 21.0, 18.5, 21.5, 20.0)
#: Setpoints of the ``near-peak`` scenario, each held 30 s.
NEAR_PEAK_SETPOINTS = (21.2, 21.3, 21.4, 21.5, 21.6)
#: Input whose steady state starts the ``falling-branch`` scenario (beyond the peak).
FALLING_BRANCH_W1 = 3.0
#: Setpoints after the initial steady state of the ``falling-branch`` scenario, 30 s each.
FALLING_BRANCH_SETPOINTS = (20.0, 20.6, 20.3)


def _check_steps(name, steps):
    out = []
    for item in steps:
        try:
            time, value = item
        except (TypeError, ValueError) as exc:
            raise ValueError(f"`{name}` must be a sequence of (time, new value) pairs; got "
                             f"{item!r}.") from exc
        time = check_finite_positive(f"{name} time", time, allow_zero=True)
        value = check_finite_positive(f"{name} value", value)
        out.append((time, value))
    return tuple(sorted(out))


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """One closed-loop experiment: initial state, reference, disturbances, noise.

    Parameters
    ----------
    name : str
        Name shown in tables and legends.
    n_samples : int
        Number of samples ``N``; the run covers ``t = 0 .. (N - 1) dt``.
    x0 : tuple of float
        Initial state ``(h, Cb)``.
    reference : array_like of shape (n_samples,) or callable
        The setpoint ``r(k)`` (mol/l), or a function ``reference(n_samples, dt, rng=...)``
        returning it (e.g. ``cstrctl.excitation.random_staircase``), drawn from the
        scenario's seed.
    dt : float, default=0.2
        Sample time (s).
    u_prev : float, default=1.0
        The input applied before the run, ``u(-1)`` (l/s).
    cb1_steps, w2_steps : tuple of (float, float), default=()
        Disturbance steps ``(time in s, new value)`` of the feed concentration ``Cb1``
        (mol/l) and the dilute feed ``w2`` (l/s).
    noise_std : float, default=0.0
        Standard deviation of the white Gaussian measurement noise on ``Cb`` (mol/l).
    seed : int, default=0
        Seed of the reference (when drawn) and of the noise (independent streams).
    description : str, default=""
        One line for tables.
    """

    name: str
    n_samples: int
    x0: tuple[float, float]
    reference: tuple[float, ...] | Callable = field(repr=False)
    dt: float = 0.2
    u_prev: float = 1.0
    cb1_steps: tuple[tuple[float, float], ...] = ()
    w2_steps: tuple[tuple[float, float], ...] = ()
    noise_std: float = 0.0
    seed: int = 0
    description: str = ""

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise TypeError(f"`name` must be a non-empty str; got {self.name!r}.")
        set_ = object.__setattr__
        set_(self, "n_samples", check_int("n_samples", self.n_samples, minimum=1))
        set_(self, "dt", check_finite_positive("dt", self.dt))
        x0 = as_float_array("x0", self.x0, shape=(2,))
        if x0[0] <= 0:
            raise ValueError(f"`x0` must have a positive level h; got h={x0[0]}.")
        set_(self, "x0", (float(x0[0]), float(x0[1])))
        if not callable(self.reference):
            ref = as_float_array("reference", self.reference, shape=(None,),
                                 allow_column=True)
            if ref.size != self.n_samples:
                raise ValueError(f"`reference` must have n_samples={self.n_samples} "
                                 f"entries; got {ref.size}.")
            set_(self, "reference", tuple(float(v) for v in ref))
        set_(self, "u_prev", check_finite_positive("u_prev", self.u_prev, allow_zero=True))
        set_(self, "cb1_steps", _check_steps("cb1_steps", self.cb1_steps))
        set_(self, "w2_steps", _check_steps("w2_steps", self.w2_steps))
        set_(self, "noise_std", check_finite_positive("noise_std", self.noise_std,
                                                       allow_zero=True))
        set_(self, "seed", check_int("seed", self.seed, minimum=0))

    @property
    def duration(self):
        """Length of the run, ``n_samples dt`` (s)."""
        return self.n_samples * self.dt

    def _streams(self):
        ref_seed, noise_seed = np.random.SeedSequence(self.seed).spawn(2)
        return np.random.default_rng(ref_seed), np.random.default_rng(noise_seed)

    def reference_signal(self) -> np.ndarray:
        """The setpoint ``r(k)``, shape (n_samples,), drawn from the seed if random."""
        if not callable(self.reference):
            return np.array(self.reference)
        ref_rng, _ = self._streams()
        ref = self.reference(self.n_samples, self.dt, rng=ref_rng)
        return as_float_array("reference()", ref, shape=(self.n_samples,),
                              allow_column=True)

    def noise_signal(self) -> np.ndarray:
        """The measurement noise, shape (n_samples,), from the seed."""
        _, noise_rng = self._streams()
        return self.noise_std * noise_rng.standard_normal(self.n_samples)

    def plant_changes(self, plant: CSTR):
        """``{k: CSTR}``: the plant to use from sample `k` on, for every disturbance step."""
        events = sorted([(t, "Cb1", v) for t, v in self.cb1_steps]
                        + [(t, "w2", v) for t, v in self.w2_steps])
        changes = {}
        params = plant.params
        for time, name, value in events:
            k = max(math.ceil(time / self.dt - 1e-9), 0)
            params = params.replace(**{name: value})
            changes[k] = CSTR(params)
        return changes

    def with_changes(self, **changes) -> Scenario:
        """A copy with some fields changed (validated again)."""
        import dataclasses

        return dataclasses.replace(self, **changes)

    def to_dict(self):
        """JSON-ready settings (a drawn reference is described, not listed)."""
        out = asdict(self)
        out["reference"] = (getattr(self.reference, "__name__", repr(self.reference))
                            if callable(self.reference) else "array")
        return out


def _staircase(values, hold, dt):
    return np.repeat(np.asarray(values, dtype=float), max(round(hold / dt), 1))


def _matlab_demo_reference(n_samples, dt, rng=None):
    from cstrctl.excitation import random_staircase

    return random_staircase(n_samples, dt, low=20.0, high=23.0, hold=20.0, rng=rng)


def scenario(name, /, **changes) -> Scenario:
    """One of the named scenarios of DESIGN.md section 3, optionally with fields changed.

    Parameters
    ----------
    name : {"matlab-demo", "steps", "disturbance", "near-peak", "falling-branch"}
        - ``matlab-demo``: MATLAB's run: reference uniform in [20, 23], a new value every
          20 s, 120 s, start ``h = 30``, ``Cb = 22``, ``u(-1) = 1``.
        - ``steps``: start at the steady state for ``w1 = 1`` (``h = 30.25``,
          ``Cb = 21.4764``); setpoints 21.4764, 19.5, 21.0, 18.5, 21.5, 20.0, each 20 s
          (600 samples), ``u(-1) = 1``.
        - ``disturbance``: regulate at 21.0 from its steady state (``w1 = 0.7254``): ``Cb1``
          24.9 -> 24.6 at 20 s, ``w2`` 0.1 -> 0.11 at 60 s (21.0 stays reachable; the
          needed input rises to 1.03, nearer the peak), noise std 0.02 mol/l, 120 s.
        - ``near-peak``: from the steady state at 21.2 (``w1 = 0.812``), setpoints 21.2,
          21.3, 21.4, 21.5, 21.6 (peak 21.666), each 30 s (750 samples).
        - ``falling-branch``: from the steady state at ``w1 = 3`` (``h = 240.25``,
          ``Cb = 20.692``), beyond the peak where the steady-state gain is negative,
          setpoints 20.0, 20.6, 20.3, each 30 s after 30 s at the start (600 samples): far
          from the linear MPC's linearisation point at ``w1 = 1``, whose gain has the
          other sign.
    **changes
        Fields to override (e.g. ``seed=3``, ``noise_std=0.05``). The setpoint holds are
        in seconds, so a changed ``dt`` keeps them; a changed ``n_samples`` without a
        ``reference`` cuts the preset's reference or extends its last setpoint.

    Returns
    -------
    Scenario

    Examples
    --------
    >>> s = scenario("steps")
    >>> s.n_samples, s.x0[0], round(s.x0[1], 4), s.reference[100]
    (600, 30.25, 21.4764, 19.5)
    >>> scenario("steps", dt=0.1).n_samples
    1200
    """
    if name not in SCENARIOS:
        raise ValueError(f"`name` must be one of {sorted(SCENARIOS)}; got {name!r}.")
    return SCENARIOS[name](**changes)


def _preset(base, duration, changes):
    """A Scenario from preset fields `base`, `duration` (s) and user `changes`."""
    dt = check_finite_positive("dt", changes.get("dt", 0.2))
    fields = {**base, "dt": dt, "n_samples": max(round(duration / dt), 1)}
    if "hold" in fields:
        fields["reference"] = _staircase(fields.pop("reference"), fields.pop("hold"), dt)
    fields.update(changes)
    ref = fields["reference"]
    if "reference" not in changes and not callable(ref):
        n = check_int("n_samples", fields["n_samples"], minimum=1)
        ref = np.asarray(ref)[:n]
        fields["reference"] = np.concatenate([ref, np.full(n - ref.size, ref[-1])])
    return Scenario(**fields)


def _steps(**changes):
    ss = CSTR().steady_states(1.0)[0]
    base = dict(name="steps", x0=(ss.h, ss.Cb), reference=STEPS_SETPOINTS, hold=20.0,
                u_prev=1.0,
                description="setpoint steps 21.4764, 19.5, 21.0, 18.5, 21.5, 20.0 (20 s each)")
    return _preset(base, 120.0, changes)


def _matlab_demo(**changes):
    base = dict(name="matlab-demo", x0=(30.0, 22.0), reference=_matlab_demo_reference,
                u_prev=1.0,
                description="random setpoints in [20, 23], new every 20 s (MATLAB's demo)")
    return _preset(base, 120.0, changes)


def _disturbance(**changes):
    plant = CSTR()
    w1 = plant.inputs_for_concentration(21.0)[0]
    ss = plant.steady_states(w1)[0]
    base = dict(name="disturbance", x0=(ss.h, ss.Cb), reference=(21.0,), hold=120.0,
                u_prev=w1, cb1_steps=((20.0, 24.6),), w2_steps=((60.0, 0.11),),
                noise_std=0.02,
                description="regulate at 21.0; Cb1 24.9->24.6 at 20 s, w2 0.1->0.11 at 60 s,"
                            " noise 0.02")
    return _preset(base, 120.0, changes)


def _near_peak(**changes):
    plant = CSTR()
    w1 = plant.inputs_for_concentration(NEAR_PEAK_SETPOINTS[0])[0]
    ss = plant.steady_states(w1)[0]
    base = dict(name="near-peak", x0=(ss.h, ss.Cb), reference=NEAR_PEAK_SETPOINTS, hold=30.0,
                u_prev=w1,
                description="setpoints 21.2 -> 21.6 towards the peak 21.666 (30 s each)")
    return _preset(base, 150.0, changes)


def _falling_branch(**changes):
    ss = CSTR().steady_states(FALLING_BRANCH_W1)[0]
    base = dict(name="falling-branch", x0=(ss.h, ss.Cb),
                reference=(ss.Cb, *FALLING_BRANCH_SETPOINTS), hold=30.0,
                u_prev=FALLING_BRANCH_W1,
                description="beyond the peak (start at w1 = 3): setpoints 20.0, 20.6, 20.3"
                            " (30 s each)")
    return _preset(base, 120.0, changes)


#: The named scenarios: name -> factory taking field overrides.
SCENARIOS = {"matlab-demo": _matlab_demo, "steps": _steps, "disturbance": _disturbance,
             "near-peak": _near_peak, "falling-branch": _falling_branch}
_named = scenario


# ------------------------------------------------------------------------------ metrics
@dataclass(frozen=True, kw_only=True)
class SegmentMetrics:
    """Metrics of one constant-setpoint segment ``k = start .. stop - 1``.

    Attributes
    ----------
    start, stop : int
        Sample indices (stop exclusive).
    t_start : float
        Start time (s).
    setpoint : float
        ``r`` over the segment.
    step : float
        ``r - Cb(start)``: the step the controller is asked to make.
    overshoot : float
        ``max(0, max_k sign(step) (Cb(k) - r)) / |step|`` in percent; NaN if
        ``|step| <= band``.
    settling_time : float
        Time from the segment start until ``Cb`` enters ``|Cb - r| <= band`` for good (s);
        NaN if it is outside the band at the segment's last sample.
    band : float
        ``max(settling_fraction |step|, settling_floor)`` (mol/l).
    offset : float
        ``r - Cb(stop - 1)``, at the segment's last sample.
    """

    start: int
    stop: int
    t_start: float
    setpoint: float
    step: float
    overshoot: float
    settling_time: float
    band: float
    offset: float


@dataclass(frozen=True, kw_only=True)
class ClosedLoopMetrics:
    """The closed-loop metrics of DESIGN.md section 3 (see :func:`closed_loop_metrics`)."""

    iae: float
    ise: float
    itae: float
    max_overshoot: float
    max_settling_time: float
    n_unsettled: int
    max_abs_offset: float
    tv_u: float
    time_on_bound: float
    n_failed: int
    u_min: float
    u_max: float
    solve_ms_median: float
    solve_ms_p95: float
    segments: tuple[SegmentMetrics, ...] = ()

    def to_dict(self, *, segments=True):
        """JSON-ready dict (NaN becomes None)."""
        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v

        out = {k: clean(v) for k, v in asdict(self).items() if k != "segments"}
        if segments:
            out["segments"] = [{k: clean(v) for k, v in asdict(s).items()}
                               for s in self.segments]
        return out

    def summary(self):
        """A readable multi-line summary."""
        lines = [f"IAE {self.iae:.3f}  ISE {self.ise:.3f}  ITAE {self.itae:.1f}",
                 f"TV(u) {self.tv_u:.3f}  u in [{self.u_min:.3f}, {self.u_max:.3f}]  "
                 f"time on a bound {self.time_on_bound:.1f} s  failed steps {self.n_failed}",
                 f"max overshoot {self.max_overshoot:.2f} %  max settling "
                 f"{self.max_settling_time:.1f} s ({self.n_unsettled} unsettled)  "
                 f"max |offset| {self.max_abs_offset:.4f}",
                 f"solve time median {self.solve_ms_median:.3f} ms  p95 "
                 f"{self.solve_ms_p95:.3f} ms",
                 "  t (s)  setpoint    step  overshoot %  settling s    offset"]
        for s in self.segments:
            lines.append(f"{s.t_start:7.1f} {s.setpoint:9.4f} {s.step:7.3f} "
                         f"{s.overshoot:12.2f} {s.settling_time:11.1f} {s.offset:9.4f}")
        return "\n".join(lines)


def _segments(r):
    change = np.flatnonzero(np.diff(r)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [r.size]])
    return zip(starts.tolist(), stops.tolist(), strict=True)


def closed_loop_metrics(y, u, r, *, dt, u_prev, u_bounds=(0.0, 4.0), solve_time=None,
                        success=None, settling_fraction=0.02, settling_floor=0.005
                        ) -> ClosedLoopMetrics:
    """Metrics of a closed-loop record.

    Parameters
    ----------
    y : array_like, shape (n_samples,)
        True output ``Cb(k)`` at ``t = k dt``, sampled before ``u(k)`` is applied (mol/l).
    u : array_like, shape (n_samples,)
        Applied inputs (l/s).
    r : array_like, shape (n_samples,)
        Setpoints.
    dt : float
        Sample time (s).
    u_prev : float
        ``u(-1)``, the input before the run.
    u_bounds : (float, float), default=(0, 4)
        Input bounds, for the time on a bound.
    solve_time : array_like, shape (n_samples,), optional
        Per-step controller time (s).
    success : array_like of bool, shape (n_samples,), optional
        Per-step success flags.
    settling_fraction : float, default=0.02
        Settling band as a fraction of the step size.
    settling_floor : float, default=0.005
        Smallest settling band (mol/l), so tiny steps are judged against a sensible band.

    Returns
    -------
    ClosedLoopMetrics

    Raises
    ------
    ValueError
        If the record is empty, the lengths differ, a signal is not finite or ``dt <= 0``.

    Notes
    -----
    With ``e(k) = r(k) - Cb(k)``, ``t_k = k dt`` and ``N`` samples (DESIGN.md section 3):
    ``IAE = dt sum |e(k)|``, ``ISE = dt sum e(k)**2``, ``ITAE = dt sum t_k |e(k)|``,
    ``TV(u) = sum_{k=0}^{N-1} |u(k) - u(k-1)|`` from ``u(-1) = u_prev``. A segment is a run
    of constant ``r``; its step is measured from the output at its start, so overshoot and
    settling describe what the controller had to do, whatever the previous segment left.
    The time on a bound counts samples with ``u`` within ``1e-9 (u_max - u_min)`` of a
    bound, times ``dt``. ``max_overshoot`` and ``max_settling_time`` skip NaN segments
    (``n_unsettled`` counts those that never settle); they are NaN if all are.

    Examples
    --------
    >>> m = closed_loop_metrics([0.0, 0.5, 1.0], [1.0, 1.0, 2.0], [1.0, 1.0, 1.0],
    ...                         dt=0.5, u_prev=0.0)
    >>> m.iae, m.ise, m.itae, m.tv_u
    (0.75, 0.625, 0.125, 2.0)
    """
    y = as_float_array("y", y, shape=(None,), allow_column=True)
    n = y.size
    if n == 0:
        raise ValueError("`y` must have at least 1 sample; got 0.")
    u = as_float_array("u", u, shape=(n,), allow_column=True)
    r = as_float_array("r", r, shape=(n,), allow_column=True)
    dt = check_finite_positive("dt", dt)
    lo, hi = (float(b) for b in u_bounds)
    e = r - y
    t = dt * np.arange(n)
    tv = float(np.abs(np.diff(np.concatenate([[float(u_prev)], u]))).sum())
    tol = 1e-9 * (hi - lo)
    on_bound = (u <= lo + tol) | (u >= hi - tol)
    segments = []
    for start, stop in _segments(r):
        setpoint = r[start]
        step = setpoint - y[start]
        band = max(settling_fraction * abs(step), settling_floor)
        seg = y[start:stop]
        if abs(step) > band:
            overshoot = 100.0 * max(0.0, float(np.max(np.sign(step) * (seg - setpoint))))
            overshoot /= abs(step)
        else:
            overshoot = float("nan")
        outside = np.flatnonzero(np.abs(seg - setpoint) > band)
        if outside.size == 0:
            settling = 0.0
        elif outside[-1] == seg.size - 1:
            settling = float("nan")
        else:
            settling = float(outside[-1] + 1) * dt
        segments.append(SegmentMetrics(start=start, stop=stop, t_start=start * dt,
                                       setpoint=float(setpoint), step=float(step),
                                       overshoot=float(overshoot), settling_time=settling,
                                       band=float(band), offset=float(setpoint - seg[-1])))

    def nanmax(values):
        values = [v for v in values if math.isfinite(v)]
        return max(values) if values else float("nan")

    if solve_time is None:
        ms_median = ms_p95 = float("nan")
    else:
        ms = 1e3 * as_float_array("solve_time", solve_time, shape=(n,))
        ms_median, ms_p95 = (float(v) for v in np.percentile(ms, [50, 95]))
    n_failed = 0 if success is None else int(n - np.count_nonzero(success))
    return ClosedLoopMetrics(
        iae=float(dt * np.abs(e).sum()), ise=float(dt * (e**2).sum()),
        itae=float(dt * (t * np.abs(e)).sum()),
        max_overshoot=nanmax(s.overshoot for s in segments),
        max_settling_time=nanmax(s.settling_time for s in segments),
        n_unsettled=sum(not math.isfinite(s.settling_time) for s in segments),
        max_abs_offset=max(abs(s.offset) for s in segments), tv_u=tv,
        time_on_bound=float(dt * np.count_nonzero(on_bound)), n_failed=n_failed,
        u_min=float(u.min()), u_max=float(u.max()), solve_ms_median=ms_median,
        solve_ms_p95=ms_p95, segments=tuple(segments))


# ------------------------------------------------------------------------------- result
_ARRAYS = ("t", "y", "y_measured", "u", "r", "h", "solve_time", "success", "status",
           "iterations", "cost", "x_final")


@dataclass(kw_only=True, eq=False)
class ClosedLoopResult:
    """The record of one closed-loop run.

    Attributes
    ----------
    t : ndarray, shape (n_samples,)
        Sample times ``k dt`` (s).
    y, y_measured : ndarray, shape (n_samples,)
        True and measured concentration ``Cb(k)`` (mol/l).
    u : ndarray, shape (n_samples,)
        Applied input ``w1(k)`` (l/s), held over ``[k dt, (k+1) dt)``.
    r : ndarray, shape (n_samples,)
        Setpoint (mol/l).
    h : ndarray, shape (n_samples,)
        Level.
    solve_time : ndarray, shape (n_samples,)
        Controller time per step (s).
    success : ndarray of bool, status, iterations : ndarray of int, cost : ndarray
        Per-step diagnostics (``StepInfo``).
    x_final : ndarray, shape (2,)
        The state at ``t = n_samples dt``.
    dt, u_prev : float
        Sample time (s) and ``u(-1)``.
    u_bounds : tuple of float
        The controller's input bounds.
    scenario : str
        Scenario name.
    controller : str
        Controller label (name and settings) for legends.
    metadata : dict
        Scenario settings, controller class and settings (JSON-ready).
    """

    t: np.ndarray
    y: np.ndarray
    y_measured: np.ndarray
    u: np.ndarray
    r: np.ndarray
    h: np.ndarray
    solve_time: np.ndarray
    success: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    cost: np.ndarray
    x_final: np.ndarray
    dt: float
    u_prev: float
    u_bounds: tuple[float, float]
    scenario: str
    controller: str
    metadata: dict = field(default_factory=dict)

    @property
    def n_samples(self):
        """Number of samples."""
        return self.t.size

    @property
    def n_failed(self):
        """Number of failed controller steps."""
        return int(self.success.size - np.count_nonzero(self.success))

    def metrics(self, **kwargs) -> ClosedLoopMetrics:
        """:func:`closed_loop_metrics` of this run (keywords: the settling band)."""
        return closed_loop_metrics(self.y, self.u, self.r, dt=self.dt, u_prev=self.u_prev,
                                   u_bounds=self.u_bounds, solve_time=self.solve_time,
                                   success=self.success, **kwargs)

    def summary(self):
        """Scenario, controller and metrics as readable text."""
        return (f"scenario {self.scenario}, controller {self.controller}, "
                f"{self.n_samples} samples of {self.dt:g} s\n{self.metrics().summary()}")

    def plot(self, axes=None, *, label=None, reference=True):
        """Output with reference, control signal and level against time.

        Parameters
        ----------
        axes : sequence of 3 matplotlib Axes, optional
            Where to draw (e.g. to overlay several controllers); a new figure if omitted.
        label : str, optional
            Legend entry; default the controller label.
        reference : bool, default=True
            Draw the reference (turn off when overlaying runs of one scenario).

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt

        if axes is None:
            fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 7),
                                     layout="constrained")
        else:
            fig = axes[0].figure
        label = self.controller if label is None else label
        ax_y, ax_u, ax_h = axes
        if reference:
            ax_y.step(self.t, self.r, where="post", color="k", ls="--", lw=1,
                      label="reference")
        if np.any(self.y_measured != self.y):
            ax_y.plot(self.t, self.y_measured, lw=0.5, alpha=0.4, label=f"{label}, measured")
        ax_y.plot(self.t, self.y, label=label)
        ax_y.set_ylabel("Cb (mol/l)")
        ax_y.set_title(f"scenario {self.scenario}")
        ax_y.legend(fontsize="small")
        ax_u.step(self.t, self.u, where="post", label=label)
        for bound in self.u_bounds:
            ax_u.axhline(bound, color="0.6", ls=":", lw=1)
        ax_u.set_ylabel("w1 (l/s)")
        ax_h.plot(self.t, self.h, label=label)
        ax_h.set_ylabel("level h (model units)")
        ax_h.set_xlabel("t (s)")
        return fig

    def save(self, path):
        """Save as ``.npz`` (no pickle) with the scalars and metadata as a JSON string."""
        meta = {"dt": self.dt, "u_prev": self.u_prev, "u_bounds": list(self.u_bounds),
                "scenario": self.scenario, "controller": self.controller,
                "metadata": self.metadata}
        arrays = {name: getattr(self, name) for name in _ARRAYS}
        np.savez(Path(path), **arrays, meta=np.array(json.dumps(meta)))

    @classmethod
    def load(cls, path) -> ClosedLoopResult:
        """Load a result written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as data:
            arrays = {name: data[name] for name in _ARRAYS}
            meta = json.loads(str(data["meta"]))
        meta["u_bounds"] = tuple(meta["u_bounds"])
        return cls(**arrays, **meta)


# ------------------------------------------------------------------------------- runner
def _controller_metadata(controller):
    settings = getattr(controller, "settings", None)
    out = {"class": type(controller).__name__, "name": controller.name}
    if callable(settings):
        try:
            out["settings"] = json.loads(json.dumps(settings()))
        except TypeError:
            pass
    return out


def run_closed_loop(plant, controller, scenario, *, label=None) -> ClosedLoopResult:
    """Simulate plant + controller over a scenario.

    Parameters
    ----------
    plant : CSTR
        The plant; disturbance steps replace its parameters from their time on.
    controller : Controller
        Any controller of the protocol; reset here with ``y0`` the first measurement and
        ``u0 = scenario.u_prev`` (and ``x0`` if it ``uses_state``).
    scenario : Scenario or str
        The experiment, or the name of a preset (see :func:`scenario`).
    label : str, optional
        Controller label for legends; default ``controller.label`` if it has one, else
        ``controller.name``.

    Returns
    -------
    ClosedLoopResult

    Notes
    -----
    Failed controller steps do not stop the run: the protocol applies a fallback input and
    the step is flagged in ``success``. Only controllers with ``uses_state`` see the true
    state; they get it without noise.

    Examples
    --------
    >>> from cstrctl.controllers import OpenLoop
    >>> res = run_closed_loop(CSTR(), OpenLoop(), scenario("steps", n_samples=10,
    ...                       reference=[21.4764] * 10))
    >>> round(res.metrics().iae, 4), res.metrics().tv_u
    (0.0, 0.0)
    """
    sc = _named(scenario) if isinstance(scenario, str) else scenario
    if not isinstance(plant, CSTR):
        raise TypeError(f"`plant` must be a CSTR; got {type(plant).__name__}.")
    if not isinstance(controller, Controller):
        raise TypeError(f"`controller` must be a Controller; got "
                        f"{type(controller).__name__}.")
    if not isinstance(sc, Scenario):
        raise TypeError(f"`scenario` must be a Scenario or a preset name; got "
                        f"{type(sc).__name__}.")
    if abs(controller.dt - sc.dt) > 1e-12 * sc.dt:
        raise ValueError(f"the controller's dt={controller.dt} differs from the scenario's "
                         f"dt={sc.dt}.")
    n, dt = sc.n_samples, sc.dt
    r = sc.reference_signal()
    noise = sc.noise_signal()
    changes = sc.plant_changes(plant)
    x = np.array(sc.x0, dtype=float)
    y = np.empty(n)
    y_meas = np.empty(n)
    u = np.empty(n)
    h = np.empty(n)
    solve_time = np.empty(n)
    success = np.empty(n, dtype=bool)
    status = np.empty(n, dtype=np.int64)
    iterations = np.empty(n, dtype=np.int64)
    cost = np.empty(n)
    uses_state = controller.uses_state
    current = plant
    for k in range(n):
        current = changes.get(k, current)
        y[k], h[k] = x[1], x[0]
        y_meas[k] = x[1] + noise[k]
        if k == 0:
            controller.reset(y0=y_meas[0], u0=sc.u_prev, x0=x.copy() if uses_state else None)
        u[k] = controller.step(y_meas[k], r[k], x=x.copy() if uses_state else None)
        info = controller.last_info
        solve_time[k], success[k], status[k] = info.solve_time, info.success, info.status
        iterations[k], cost[k] = info.iterations, info.cost
        x = current.step(x, u[k], dt)
    if label is None:
        label = getattr(controller, "label", None) or controller.name
    metadata = {"scenario": sc.to_dict(), "controller": _controller_metadata(controller),
                "plant": asdict(plant.params)}
    return ClosedLoopResult(t=dt * np.arange(n), y=y, y_measured=y_meas, u=u, r=r, h=h,
                            solve_time=solve_time, success=success, status=status,
                            iterations=iterations, cost=cost, x_final=x, dt=dt,
                            u_prev=sc.u_prev, u_bounds=(controller.u_min, controller.u_max),
                            scenario=sc.name, controller=str(label), metadata=metadata)
