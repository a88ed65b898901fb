"""Closed-loop metrics: IAE, ISE, ITAE, overshoot, settling, offsets, TV(u), time on a bound.

:func:`closed_loop_metrics` reads a record (true output, applied input, setpoint, and
optionally which setpoints the true plant can hold and which samples were bad) and
returns :class:`ClosedLoopMetrics`, with one :class:`SegmentMetrics` per run of constant
setpoint, as docs/design.md section 3 defines them. The metrics do not flatter: a segment
that never settles makes the largest settling time infinite, offsets are scored only at
reachable setpoints, and failed steps and bad samples are counted.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from cstrctl._validate import as_float_array, check_finite_positive

__all__ = ["ClosedLoopMetrics", "SegmentMetrics", "closed_loop_metrics"]


@dataclass(frozen=True, kw_only=True)
class SegmentMetrics:
    """Metrics of one constant-setpoint segment, samples ``k = start, ..., stop - 1``.

    Parameters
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
    reachable : bool, default=True
        Whether the true plant can hold the setpoint at steady state (at the segment's
        last sample).
    saturated : bool, default=False
        Whether the input is on a bound at the segment's last sample (within
        ``1e-4 (u_max - u_min)``: a QP solver meets a bound to its tolerance only).
    scored : bool, default=True
        Whether `offset` counts as an offset: at a reachable setpoint, unless the segment
        ends in a saturated transient (input on a bound with ``|r - Cb|`` still shrinking
        over the last second). A segment that ends pinned at a bound with the error not
        shrinking (a runaway) is scored.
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
    reachable: bool = True
    saturated: bool = False
    scored: bool = True


@dataclass(frozen=True, kw_only=True)
class ClosedLoopMetrics:
    """The closed-loop metrics of docs/design.md section 3 (see :func:`closed_loop_metrics`).

    Parameters
    ----------
    iae, ise, itae : float
        Integrals of the absolute, squared and time-weighted absolute tracking error.
    max_overshoot : float
        Largest segment overshoot (%), NaN if no segment has one.
    max_settling_time : float
        Largest settling time of the segments that settle (s), NaN if none does. It skips
        the segments that never settle, so read it with `n_unsettled` (or use
        `max_settling_time_reachable`, which does not flatter).
    n_unsettled : int
        Segments that never settle (at reachable and unreachable setpoints).
    max_abs_offset : float
        Largest ``|r - Cb|`` at the end of a segment (mol/l).
    tv_u : float
        Total variation of the input from ``u(-1)`` (l/s).
    time_on_bound : float
        Time with the input on a bound (s).
    n_failed : int
        Failed controller steps.
    u_min, u_max : float
        Range of the applied input (l/s).
    solve_ms_median, solve_ms_p95 : float
        Median and 95th percentile of the controller time per step (ms), NaN if unknown.
    segments : tuple of SegmentMetrics, default=()
        The segments of constant setpoint.
    max_settling_time_reachable : float, default=nan
        Largest settling time of the segments at reachable setpoints (s): infinite as
        soon as one of them never settles, so an unsettled loop never shows a small
        settling time; NaN if no setpoint is reachable.
    n_unsettled_reachable : int, default=0
        Segments at reachable setpoints that never settle.
    n_unreachable : int, default=0
        Segments whose setpoint the true plant cannot hold (flagged, not scored).
    max_abs_offset_reachable : float, default=nan
        Largest ``|r - Cb|`` at the end of a scored segment (``SegmentMetrics.scored``),
        NaN if none is scored.
    n_saturated_reachable : int, default=0
        Segments at reachable setpoints that end with the input on a bound.
    iae_reachable : float, default=nan
        IAE over the samples whose setpoint the true plant can hold (`iae` when every
        setpoint is reachable, NaN if none is): at an unreachable setpoint the error is
        the plant's, and a controller that rides a transient above the peak, the level
        climbing onto the falling branch, would score better there than one that holds
        the peak.
    n_bad_samples : int, default=0
        Steps skipped for a non-finite measurement or setpoint (also in `n_failed`).
    longest_bad_burst : int, default=0
        Longest run of consecutive bad samples.
    """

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
    max_settling_time_reachable: float = float("nan")
    n_unsettled_reachable: int = 0
    n_unreachable: int = 0
    max_abs_offset_reachable: float = float("nan")
    n_saturated_reachable: int = 0
    iae_reachable: float = float("nan")
    n_bad_samples: int = 0
    longest_bad_burst: int = 0

    def to_dict(self, *, segments=True):
        """JSON-ready dict (NaN becomes None).

        Parameters
        ----------
        segments : bool, default=True
            Include the per-segment metrics.

        Returns
        -------
        dict
        """
        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v

        out = {k: clean(v) for k, v in asdict(self).items() if k != "segments"}
        if segments:
            out["segments"] = [{k: clean(v) for k, v in asdict(s).items()}
                               for s in self.segments]
        return out

    def summary(self):
        """A readable multi-line summary.

        Returns
        -------
        str
        """
        lines = [f"IAE {self.iae:.3f}  ISE {self.ise:.3f}  ITAE {self.itae:.1f}",
                 f"TV(u) {self.tv_u:.3f}  u in [{self.u_min:.3f}, {self.u_max:.3f}]  "
                 f"time on a bound {self.time_on_bound:.1f} s  failed steps {self.n_failed}",
                 f"max overshoot {self.max_overshoot:.2f} %  max settling "
                 f"{self.max_settling_time:.1f} s ({self.n_unsettled} unsettled)  "
                 f"max |offset| {self.max_abs_offset:.4f}",
                 f"at reachable setpoints: IAE {self.iae_reachable:.3f}  max |offset| "
                 f"{self.max_abs_offset_reachable:.4f}"
                 f"  max settling {self.max_settling_time_reachable:.1f} s "
                 f"({self.n_unsettled_reachable} unsettled)  "
                 f"{self.n_saturated_reachable} ending on a bound  "
                 f"({self.n_unreachable} unreachable)",
                 f"bad samples {self.n_bad_samples} (longest burst "
                 f"{self.longest_bad_burst})",
                 f"solve time median {self.solve_ms_median:.3f} ms  p95 "
                 f"{self.solve_ms_p95:.3f} ms",
                 "  t (s)  setpoint    step  overshoot %  settling s    offset  flags"]
        for s in self.segments:
            flags = " ".join(flag for flag, on in (("unreachable", not s.reachable),
                                                   ("saturated", s.saturated),
                                                   ("not-scored", not s.scored)) if on)
            lines.append(f"{s.t_start:7.1f} {s.setpoint:9.4f} {s.step:7.3f} "
                         f"{s.overshoot:12.2f} {s.settling_time:11.1f} {s.offset:9.4f}  "
                         f"{flags}".rstrip())
        return "\n".join(lines)


def _segments(r):
    change = np.flatnonzero(np.diff(r)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [r.size]])
    return zip(starts.tolist(), stops.tolist(), strict=True)


def _longest_run(flags):
    """Length of the longest run of True in a bool array."""
    if not flags.any():
        return 0
    edges = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return int((np.flatnonzero(edges == -1) - np.flatnonzero(edges == 1)).max())


def _bool_array(name, value, n):
    arr = np.asarray(value)
    if arr.shape != (n,) or arr.dtype != bool:
        raise ValueError(f"`{name}` must be a bool array of shape ({n},); got "
                         f"{arr.dtype} of shape {arr.shape}.")
    return arr


def closed_loop_metrics(y, u, r, *, dt, u_prev, u_bounds=(0.0, 4.0), solve_time=None,
                        success=None, settling_fraction=0.02, settling_floor=0.005,
                        reachable=None, bad_samples=None) -> ClosedLoopMetrics:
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
    reachable : array_like of bool, shape (n_samples,), optional
        Whether the true plant can hold ``r(k)`` (``Scenario.reachable``); every setpoint
        is taken as reachable if omitted.
    bad_samples : array_like of bool, shape (n_samples,), optional
        Steps skipped for a non-finite measurement or setpoint.

    Returns
    -------
    ClosedLoopMetrics

    Raises
    ------
    ValueError
        If the record is empty, the lengths differ, a signal is not finite, ``dt <= 0`` or
        `reachable` or `bad_samples` is not a bool array of the record's length.

    Notes
    -----
    With ``e(k) = r(k) - Cb(k)``, ``t_k = k dt`` and ``N`` samples (docs/design.md section 3):
    ``IAE = dt sum |e(k)|``, ``ISE = dt sum e(k)**2``, ``ITAE = dt sum t_k |e(k)|``,
    ``TV(u) = sum_{k=0}^{N-1} |u(k) - u(k-1)|`` from ``u(-1) = u_prev``. A segment is a run
    of constant ``r``; its step is measured from the output at its start, so overshoot and
    settling describe what the controller had to do, whatever the previous segment left.
    The time on a bound counts samples with ``u`` within ``1e-9 (u_max - u_min)`` of a
    bound, times ``dt``. ``max_overshoot`` and ``max_settling_time`` skip NaN segments
    (``n_unsettled`` counts those that never settle); they are NaN if all are.
    ``max_settling_time_reachable`` is infinite as soon as one segment at a reachable
    setpoint never settles, so an unsettled loop never shows a small settling time
    (unsettled segments at unreachable setpoints are flagged, not scored). An offset is
    ``r - Cb`` at a segment's last sample, scored in ``max_abs_offset_reachable`` only
    at a reachable setpoint and not when the segment ends in a saturated transient: the
    input on a bound and ``|r - Cb|`` smaller than it was one second (at least one
    sample) before. A segment that ends with the input pinned at a bound and the error
    not shrinking is scored (and counted in ``n_saturated_reachable``).
    ``max_abs_offset`` is the largest over every segment, as before.
    ``iae_reachable = dt sum |e(k)|`` over the samples ``k`` with ``reachable[k]``.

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
    reach = (np.ones(n, dtype=bool) if reachable is None
             else _bool_array("reachable", reachable, n))
    bad = (np.zeros(n, dtype=bool) if bad_samples is None
           else _bool_array("bad_samples", bad_samples, n))
    lookback = max(round(1.0 / dt), 1)
    pinned = (u <= lo + 1e-4 * (hi - lo)) | (u >= hi - 1e-4 * (hi - lo))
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
        last = stop - 1
        saturated = bool(pinned[last])
        before = max(last - lookback, start)
        shrinking = before < last and abs(e[last]) < abs(e[before])
        segments.append(SegmentMetrics(start=start, stop=stop, t_start=start * dt,
                                       setpoint=float(setpoint), step=float(step),
                                       overshoot=float(overshoot), settling_time=settling,
                                       band=float(band), offset=float(setpoint - seg[-1]),
                                       reachable=bool(reach[last]), saturated=saturated,
                                       scored=bool(reach[last]
                                                   and not (saturated and shrinking))))

    def nanmax(values):
        values = [v for v in values if math.isfinite(v)]
        return max(values) if values else float("nan")

    if solve_time is None:
        ms_median = ms_p95 = float("nan")
    else:
        ms = 1e3 * as_float_array("solve_time", solve_time, shape=(n,))
        ms_median, ms_p95 = (float(v) for v in np.percentile(ms, [50, 95]))
    n_failed = 0 if success is None else int(n - np.count_nonzero(success))
    unsettled_reachable = sum(s.reachable and not math.isfinite(s.settling_time)
                              for s in segments)
    settling_reachable = (float("inf") if unsettled_reachable
                          else nanmax(s.settling_time for s in segments if s.reachable))
    return ClosedLoopMetrics(
        iae=float(dt * np.abs(e).sum()), ise=float(dt * (e**2).sum()),
        itae=float(dt * (t * np.abs(e)).sum()),
        max_overshoot=nanmax(s.overshoot for s in segments),
        max_settling_time=nanmax(s.settling_time for s in segments),
        n_unsettled=sum(not math.isfinite(s.settling_time) for s in segments),
        max_abs_offset=max(abs(s.offset) for s in segments), tv_u=tv,
        time_on_bound=float(dt * np.count_nonzero(on_bound)), n_failed=n_failed,
        u_min=float(u.min()), u_max=float(u.max()), solve_ms_median=ms_median,
        solve_ms_p95=ms_p95, segments=tuple(segments),
        max_settling_time_reachable=settling_reachable,
        n_unsettled_reachable=int(unsettled_reachable),
        n_unreachable=sum(not s.reachable for s in segments),
        max_abs_offset_reachable=nanmax(abs(s.offset) for s in segments if s.scored),
        n_saturated_reachable=sum(s.reachable and s.saturated for s in segments),
        iae_reachable=float(dt * np.abs(e[reach]).sum()) if reach.any() else float("nan"),
        n_bad_samples=int(np.count_nonzero(bad)), longest_bad_burst=_longest_run(bad))
