"""The protocol every controller follows, so that one closed-loop runner drives them all."""

from __future__ import annotations

import abc
import math
import time
from dataclasses import dataclass

import numpy as np

from cstrctl._validate import check_finite_positive

__all__ = ["BAD_SAMPLE_STATUS", "Controller", "ControllerError", "StepInfo"]

#: ``StepInfo.status`` of a step skipped because its measurement or setpoint was not finite.
BAD_SAMPLE_STATUS = -3


class ControllerError(RuntimeError):
    """A controller step failed (solver error, non-convergence, a non-finite measurement or
    setpoint) and ``strict`` was set."""


@dataclass(kw_only=True)
class StepInfo:
    """Diagnostics of one controller step.

    Parameters
    ----------
    success : bool
        Whether the step's optimisation (if any) succeeded; a failed step applied a
        fallback input.
    status : int
        Solver status code (0 = success; otherwise solver-specific).
    message : str
        Solver message.
    cost : float
        Optimal cost of the step (NaN for controllers without one).
    iterations : int
        Solver iterations used.
    solve_time : float
        Wall-clock time of the step (s), measured by :meth:`Controller.step`.
    """

    success: bool = True
    status: int = 0
    message: str = ""
    cost: float = float("nan")
    iterations: int = 0
    solve_time: float = 0.0


class Controller(abc.ABC):
    """Base class: ``reset`` once, then ``step(y_measured, r) -> u`` every sample.

    Subclasses implement :meth:`_reset` and :meth:`_compute`. This class times each step,
    clips the input to the bounds, and turns a failed step into a fallback input (the
    subclass's :meth:`_fallback`, by default the last input) that is flagged in
    :attr:`last_info` and counted in :attr:`n_failed`, or raises :class:`ControllerError`
    when ``strict`` is set.

    A bad sample, a measurement ``y`` or setpoint ``r`` (or, for a controller that
    ``uses_state``, a state ``x``) that is not finite, is caught here, before the
    subclass sees it: the step is failed (``success=False``, status
    :data:`BAD_SAMPLE_STATUS`, a message naming the bad value), the last input is held,
    and nothing of the controller's state changes (estimates, integrator, bias, input and
    output histories, warm start, the last input): the controller behaves as if it had
    not been called, and controls normally from the next good sample. Bad samples are
    counted in :attr:`n_bad_samples` (and in :attr:`n_failed`), runs of consecutive ones
    in :attr:`longest_bad_burst`.

    Parameters
    ----------
    dt : float
        Sample time (s).
    u_min, u_max : float
        Input bounds.
    strict : bool, default=False
        Raise on a failed step instead of applying a fallback input.

    Attributes
    ----------
    uses_state : bool
        Whether the controller reads the full plant state (only the ideal NMPC does); the
        closed-loop runner then passes it as ``x``.
    last_info : StepInfo
        Diagnostics of the last step.
    n_failed : int
        Number of failed steps since the last reset, bad samples included.
    n_bad_samples : int
        Steps skipped since the last reset because the measurement or setpoint was not
        finite.
    bad_burst : int
        Consecutive bad samples up to the last step (0 after a good one).
    longest_bad_burst : int
        Longest run of consecutive bad samples since the last reset.
    """

    uses_state = False
    name = "controller"

    def __init__(self, *, dt, u_min, u_max, strict=False):
        self.dt = check_finite_positive("dt", dt)
        if not (np.isfinite(u_min) and np.isfinite(u_max) and u_min < u_max):
            raise ValueError(f"input bounds must satisfy u_min < u_max; got u_min={u_min}, "
                             f"u_max={u_max}.")
        self.u_min = float(u_min)
        self.u_max = float(u_max)
        self.strict = bool(strict)
        self.last_info = StepInfo()
        self.n_failed = 0
        self.n_bad_samples = 0
        self.bad_burst = 0
        self.longest_bad_burst = 0
        self.u_last = None

    def reset(self, *, y0, u0, x0=None):
        """Start a new run from the measured output `y0`, with `u0` the input applied before.

        Parameters
        ----------
        y0 : float
            Output measured at the start.
        u0 : float
            The input applied before the first step (``u(-1)``); the first move is
            penalised against it.
        x0 : array_like, optional
            Full plant state, for controllers with ``uses_state``.

        Raises
        ------
        ValueError
            If `y0` is not finite, `u0` is outside the bounds, or `x0` is missing for a
            controller that ``uses_state``.
        """
        if not math.isfinite(float(y0)):
            raise ValueError(f"`y0` must be finite (the run starts from a measurement); "
                             f"got {float(y0)}.")
        u0 = float(u0)
        if not self.u_min <= u0 <= self.u_max:
            raise ValueError(f"`u0` must lie in [{self.u_min}, {self.u_max}]; got {u0}.")
        if self.uses_state and x0 is None:
            raise ValueError(f"`x0` is required by {type(self).__name__}, which uses the "
                             "full state.")
        self.u_last = u0
        self.n_failed = 0
        self.n_bad_samples = 0
        self.bad_burst = 0
        self.longest_bad_burst = 0
        self.last_info = StepInfo()
        self._reset(float(y0), u0, None if x0 is None else np.asarray(x0, dtype=float))

    def step(self, y_measured, r, *, x=None):
        """Compute the input to apply now.

        Parameters
        ----------
        y_measured : float
            The output measured at this sample; NaN or +-inf is a bad sample.
        r : float
            The setpoint at this sample; NaN or +-inf is a bad sample.
        x : array_like, optional
            Full plant state, read only by controllers with ``uses_state``.

        Returns
        -------
        float
            The input, within ``[u_min, u_max]``; the last input after a bad sample.

        Raises
        ------
        RuntimeError
            If :meth:`reset` was not called.
        ValueError
            If the controller ``uses_state`` and `x` is missing.
        ControllerError
            If ``strict`` is set and the step failed or the sample was bad.
        """
        if self.u_last is None:
            raise RuntimeError(f"call {type(self).__name__}.reset() before step().")
        if self.uses_state and x is None:
            raise ValueError(f"`x` is required by {type(self).__name__}, which uses the "
                             "full state.")
        start = time.perf_counter()
        y_measured, r = float(y_measured), float(r)
        x = None if x is None else np.asarray(x, dtype=float)
        bad = self._bad_sample(y_measured, r, x)
        if bad:
            return self._skip(bad, start)
        self.bad_burst = 0
        try:
            u, info = self._compute(y_measured, r, x)
        except (ArithmeticError, ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
            if self.strict:
                raise ControllerError(f"{type(self).__name__} step failed: {exc}") from exc
            u, info = None, StepInfo(success=False, status=-1, message=str(exc))
        if u is None or not math.isfinite(u) or not info.success:
            if self.strict:
                raise ControllerError(f"{type(self).__name__} step failed: {info.message}")
            info.success = False
            u = self._fallback()
        if not info.success:
            self.n_failed += 1
        u = min(max(float(u), self.u_min), self.u_max)
        info.solve_time = time.perf_counter() - start
        self.last_info = info
        self.u_last = u
        self._commit(u)
        return u

    def _bad_sample(self, y_measured, r, x):
        """What is not finite in this sample, as a message; "" for a good sample."""
        bad = [f"{name} = {value} is not finite"
               for name, value in (("measurement y", y_measured), ("setpoint r", r))
               if not math.isfinite(value)]
        if self.uses_state and not np.all(np.isfinite(x)):
            bad.append(f"state x = {x.tolist()} is not finite")
        return "; ".join(bad)

    def _skip(self, message, start):
        """A bad sample: flag and count it, hold the last input, change no state."""
        self.n_failed += 1
        self.n_bad_samples += 1
        self.bad_burst += 1
        self.longest_bad_burst = max(self.longest_bad_burst, self.bad_burst)
        if self.strict:
            raise ControllerError(f"{type(self).__name__} step failed: {message}")
        self._drop_step_inputs()
        self.last_info = StepInfo(success=False, status=BAD_SAMPLE_STATUS,
                                  message=f"bad sample, last input held: {message}",
                                  solve_time=time.perf_counter() - start)
        return self.u_last

    def _drop_step_inputs(self):  # noqa: B027 - optional hook
        """Hook: forget what was given for this step only (a reference preview)."""

    def _fallback(self):
        """Input applied after a failed step; default: the last input."""
        return self.u_last

    def _commit(self, u):  # noqa: B027 - optional hook
        """Hook called with the input actually applied (for estimators, warm starts)."""

    @abc.abstractmethod
    def _reset(self, y0, u0, x0):
        """Reset internal state (estimators, warm starts)."""

    @abc.abstractmethod
    def _compute(self, y_measured, r, x):
        """Return ``(u, StepInfo)`` for this sample."""
