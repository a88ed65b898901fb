"""A discrete PI controller with anti-windup, tuned on the linearised plant by SIMC.

The "conventional" baseline of the paper: it sees only the measured concentration and its
own past inputs.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from cstrctl._validate import check_finite_positive
from cstrctl.controllers._reachable import PeakEvidence
from cstrctl.controllers.base import Controller, StepInfo
from cstrctl.plant import CSTR

__all__ = ["PIController", "SIMCTuning", "simc_tuning"]

_ANTI_WINDUP = ("conditional", "back-calculation", "none")


@dataclass(frozen=True, kw_only=True)
class SIMCTuning:
    """The outcome of :func:`simc_tuning`: the reduced model and the PI settings.

    Parameters
    ----------
    gain : float
        Controller gain ``Kc`` (l/s per mol/l).
    integral_time : float
        Integral time ``Ti`` (s).
    tau_c : float
        Desired closed-loop time constant (s).
    k, tau1, theta : float
        The first-order-plus-delay model ``k exp(-theta s) / (tau1 s + 1)`` the rule was
        applied to (gain in mol/l per l/s, times in s).
    w1, h, Cb : float
        The operating point (steady state) of the linearisation.
    dt : float
        Sample time (s); half of it is counted as delay.
    rules : tuple of str
        The model-reduction rules that were applied, in order.
    """

    gain: float
    integral_time: float
    tau_c: float
    k: float
    tau1: float
    theta: float
    w1: float
    h: float
    Cb: float
    dt: float
    rules: tuple[str, ...]

    def to_dict(self):
        """The fields as a JSON-ready dict.

        Returns
        -------
        dict
        """
        out = asdict(self)
        out["rules"] = list(self.rules)
        return out


def _reduce_lhp_zero(T0, taus, theta):
    """Skogestad's (2003) approximation of ``(T0 s + 1) / (tau0 s + 1)``, ``T0 > 0``.

    Returns the gain factor, the new list of denominator time constants and the rule name.
    """
    if not taus:
        raise ValueError("SIMC: a numerator time constant without a denominator to cancel "
                         "it; the rule does not apply.")
    i = int(np.argmin([abs(np.log(T0 / tau)) for tau in taus]))
    tau0 = taus[i]
    rest = taus[:i] + taus[i + 1:]
    if T0 >= tau0:
        if tau0 >= theta:
            return T0 / tau0, rest, "T1: (T0 s+1)/(tau0 s+1) ~ T0/tau0"
        if T0 >= theta:
            return T0 / theta, rest, "T1a: (T0 s+1)/(tau0 s+1) ~ T0/theta"
        return 1.0, rest, "T1b: (T0 s+1)/(tau0 s+1) ~ 1"
    if T0 >= 5 * theta:
        return T0 / tau0, rest, "R1: (T0 s+1)/(tau0 s+1) ~ T0/tau0"
    tau_tilde = min(tau0, 5 * theta)
    remaining = tau_tilde - T0
    new = sorted([*rest, remaining] if remaining > 0 else rest, reverse=True)
    return tau_tilde / tau0, new, "R2: (T0 s+1)/(tau0 s+1) ~ (tau0'/tau0)/((tau0'-T0) s+1)"


def simc_tuning(plant=None, *, w1=1.0, tau_c=2.0, dt=0.2) -> SIMCTuning:
    """PI settings by Skogestad's SIMC rules on the plant linearised at a steady state.

    Parameters
    ----------
    plant : CSTR, optional
        The plant (default parameters when omitted).
    w1 : float, default=1.0
        Input of the operating point; the upper-branch steady state at this input is used.
    tau_c : float, default=2.0
        Desired closed-loop time constant (s).
    dt : float, default=0.2
        Sample time (s) of the discrete controller.

    Returns
    -------
    SIMCTuning

    Raises
    ------
    ValueError
        If the linearisation has non-real or unstable poles, or a zero steady-state gain
        (at the peak of the steady-state curve no PI tuning exists).

    Notes
    -----
    The linearisation ``CSTR.linearize`` is written, with python-control, as
    ``G(s) = K prod(T_j s + 1) / prod(tau_i s + 1)``. Following Skogestad (2003):

    1. the effective delay starts at ``theta = dt / 2`` (the zero-order hold of a discrete
       controller);
    2. a right-half-plane zero (inverse response, ``T_j < 0``) adds ``|T_j|`` to ``theta``;
    3. a left-half-plane zero ``T0`` is cancelled against the denominator time constant
       ``tau0`` closest to it, by rules T1/T1a/T1b (``T0 >= tau0``) or R1/R2 (``T0 < tau0``)
       of the paper;
    4. the half rule reduces what is left to first order: ``tau1`` (the largest) gains half
       of the second largest, ``theta`` the other half and all smaller ones;
    5. SIMC PI: ``Kc = tau1 / (k (tau_c + theta))``, ``Ti = min(tau1, 4 (tau_c + theta))``.

    At ``w1 = 1`` the plant has poles -0.0346 and -0.0182 1/s (``tau`` 28.9 and 55 s), a zero
    at -0.0058 1/s (``T0`` = 173 s) and gain 1.038. Rule T1 cancels the zero against the
    55 s pole, leaving ``k = K T0 / 55 = 3.28`` and ``tau1 = 28.9`` s, so ``k / tau1`` is the
    plant's high-frequency gain ``(Cb1 - Cb) / h = 0.113``. With ``tau_c = 2`` s and
    ``theta = 0.1`` s: ``Kc = 4.21`` l/s per mol/l and ``Ti = 8.4`` s.

    References
    ----------
    S. Skogestad, "Simple analytic rules for model reduction and PID controller tuning",
    J. Process Control 13 (2003) 291-309.

    Examples
    --------
    >>> t = simc_tuning()
    >>> round(t.gain, 2), round(t.integral_time, 2), round(t.theta, 2)
    (4.21, 8.4, 0.1)
    """
    import control  # python-control only for the tuning (slow to import)

    if plant is None:
        plant = CSTR()
    if not isinstance(plant, CSTR):
        raise TypeError(f"`plant` must be a CSTR; got {type(plant).__name__}.")
    tau_c = check_finite_positive("tau_c", tau_c)
    dt = check_finite_positive("dt", dt)
    ss = plant.steady_states(w1)[0]
    sys = plant.linearize(ss.x, ss.w1)
    poles = np.asarray(control.poles(sys))
    zeros = np.asarray(control.zeros(sys))
    K = float(np.real(control.dcgain(sys)))
    if np.any(np.abs(poles.imag) > 1e-12) or np.any(poles.real >= 0):
        raise ValueError(f"SIMC needs real stable poles; the linearisation at w1={w1} has "
                         f"poles {poles}.")
    if np.any(np.abs(zeros.imag) > 1e-12):
        raise ValueError(f"SIMC needs real zeros; the linearisation at w1={w1} has zeros "
                         f"{zeros}.")
    if abs(K) < 1e-6 or np.any(np.abs(zeros) < 1e-12):
        raise ValueError(f"the steady-state gain at w1={w1} is zero (the peak of the "
                         "steady-state curve); no PI tuning exists there.")
    taus = sorted((-1.0 / p.real for p in poles), reverse=True)
    numerators = [-1.0 / z.real for z in zeros]
    theta = dt / 2
    rules = ["theta = dt/2 (zero-order hold)"]
    for T in numerators:
        if T < 0:
            theta += -T
            rules.append("RHP zero: (1 - |T0| s) ~ exp(-|T0| s)")
    k = K
    for T in sorted((T for T in numerators if T > 0), reverse=True):
        factor, taus, rule = _reduce_lhp_zero(T, taus, theta)
        k *= factor
        rules.append(rule)
    if not taus:
        raise ValueError("SIMC: no denominator time constant left for a PI controller.")
    tau1 = taus[0]
    if len(taus) > 1:
        tau1 += taus[1] / 2
        theta += taus[1] / 2 + sum(taus[2:])
        rules.append("half rule")
    gain = tau1 / (k * (tau_c + theta))
    integral_time = min(tau1, 4 * (tau_c + theta))
    return SIMCTuning(gain=float(gain), integral_time=float(integral_time), tau_c=tau_c,
                      k=float(k), tau1=float(tau1), theta=float(theta), w1=float(ss.w1),
                      h=float(ss.h), Cb=float(ss.Cb), dt=dt, rules=tuple(rules))


class PIController(Controller):
    """Discrete positional PI controller with anti-windup.

    Parameters
    ----------
    gain : float
        Controller gain ``Kc`` (l/s per mol/l); nonzero, negative on the falling branch of
        the steady-state curve.
    integral_time : float
        Integral time ``Ti`` (s).
    dt : float, default=0.2
        Sample time (s).
    u_min, u_max : float, default=0.0, 4.0
        Input bounds (l/s).
    anti_windup : {"conditional", "back-calculation", "none"}, default="conditional"
        ``"conditional"`` stops integrating while the unclipped input is beyond a bound and
        the error drives it further out; ``"back-calculation"`` feeds the clipping error
        back into the integrator with time constant `tracking_time`.
    tracking_time : float, optional
        Tracking time ``Tt`` (s) of back-calculation; default ``Ti`` (Astrom and Hagglund).
        ``Tt = dt`` resets the integrator to the applied input every sample, which is what
        the clipped velocity form does.
    tuning : SIMCTuning, optional
        Where the settings came from (shown in :attr:`label`); set by :meth:`simc`.
    strict : bool, default=False
        Raise on a failed step instead of holding the last input.
    peak_input : float, optional
        Safe near the peak: once the loop's own data show it at or past the peak of the
        steady-state map (:class:`~cstrctl.controllers._reachable.PeakEvidence`: the
        output stalled below the setpoint while the input pushed up), the input is kept
        at or below `peak_input` (the peak's ``w1`` of the plant the tuning linearised)
        until the setpoint changes, and the integrator held by the anti-windup. None
        (the default here; :meth:`simc` sets it): no guard.

    Attributes
    ----------
    n_input_capped : int
        Steps since the last reset whose input the peak guard capped.

    Notes
    -----
    With ``e(k) = r(k) - y(k)`` and the integral term ``I`` (in input units)::

        v(k) = Kc e(k) + I(k),   u(k) = clip(v(k), u_min, u_max)
        I(k+1) = I(k) + Kc dt / Ti e(k)                 (unless held, "conditional")
        I(k+1) = I(k) + Kc dt / Ti e(k) + dt / Tt (u(k) - v(k))   ("back-calculation")

    :meth:`reset` sets ``I = u(-1)``, so a loop started at rest with zero error holds its
    input. On the ``steps`` scenario conditional integration and back-calculation with
    ``Tt = Ti`` give nearly the same IAE; the velocity form (``Tt = dt``) loses the
    proportional kick after each saturation and is about 40 % worse.

    Examples
    --------
    >>> pi = PIController.simc()
    >>> pi.reset(y0=21.4764, u0=1.0)
    >>> pi.step(21.4764, 21.4764)
    1.0
    """

    name = "pi"

    def __init__(self, *, gain, integral_time, dt=0.2, u_min=0.0, u_max=4.0,
                 anti_windup="conditional", tracking_time=None, tuning=None, strict=False,
                 peak_input=None):
        super().__init__(dt=dt, u_min=u_min, u_max=u_max, strict=strict)
        if isinstance(gain, bool) or not isinstance(gain, (int, float, np.floating,
                                                            np.integer)):
            raise TypeError(f"`gain` must be a real number; got {type(gain).__name__}.")
        if not (np.isfinite(gain) and gain != 0):
            raise ValueError(f"`gain` must be a finite nonzero number; got {gain}.")
        self.gain = float(gain)
        self.integral_time = check_finite_positive("integral_time", integral_time)
        if anti_windup not in _ANTI_WINDUP:
            raise ValueError(f"`anti_windup` must be one of {_ANTI_WINDUP}; got "
                             f"{anti_windup!r}.")
        self.anti_windup = anti_windup
        self.tracking_time = (self.integral_time if tracking_time is None
                              else check_finite_positive("tracking_time", tracking_time))
        if tuning is not None and not isinstance(tuning, SIMCTuning):
            raise TypeError(f"`tuning` must be a SIMCTuning; got {type(tuning).__name__}.")
        self.tuning = tuning
        self.peak_input = (None if peak_input is None
                           else check_finite_positive("peak_input", peak_input))
        self._evidence = None if peak_input is None else PeakEvidence(self.dt, self.u_max)
        self.n_input_capped = 0
        self._integral = None
        self._pending = None

    @classmethod
    def simc(cls, plant=None, *, w1=1.0, tau_c=2.0, dt=0.2, u_min=None, u_max=None,
             anti_windup="conditional", tracking_time=None, strict=False, peak_guard=True):
        """A PI controller tuned by :func:`simc_tuning` (defaults: w1 = 1, tau_c = 2 s).

        Parameters
        ----------
        plant : CSTR, optional
            The plant the tuning linearises (default parameters when omitted).
        w1 : float, default=1.0
            Input of the operating point (l/s).
        tau_c : float, default=2.0
            Desired closed-loop time constant (s).
        dt : float, default=0.2
            Sample time (s).
        u_min, u_max : float, optional
            Input bounds; default the plant's ``u_min``, ``u_max``.
        anti_windup : str, default='conditional'
            Anti-windup scheme (see :class:`PIController`).
        tracking_time : float, optional
            Tracking time constant of back-calculation anti-windup (s).
        strict : bool, default=False
            Raise on a failed step instead of applying the fallback input.
        peak_guard : bool, default=True
            Cap the input at `plant`'s peak ``w1`` once the loop shows it at or past
            the peak (``peak_input`` of :class:`PIController`).

        Returns
        -------
        PIController
        """
        if plant is None:
            plant = CSTR()
        tuning = simc_tuning(plant, w1=w1, tau_c=tau_c, dt=dt)
        return cls(gain=tuning.gain, integral_time=tuning.integral_time, dt=dt,
                   u_min=plant.params.u_min if u_min is None else u_min,
                   u_max=plant.params.u_max if u_max is None else u_max,
                   anti_windup=anti_windup, tracking_time=tracking_time, tuning=tuning,
                   strict=strict,
                   peak_input=plant.peak().w1 if peak_guard and tuning.gain > 0 else None)

    @property
    def label(self):
        """Name and settings, for legends."""
        source = f"SIMC tau_c={self.tuning.tau_c:g} s, " if self.tuning is not None else ""
        return (f"PI ({source}Kc={self.gain:.3g}, Ti={self.integral_time:.3g} s, "
                f"{self.anti_windup})")

    def settings(self):
        """The settings as a JSON-ready dict.

        Returns
        -------
        dict
        """
        return {"gain": self.gain, "integral_time": self.integral_time, "dt": self.dt,
                "u_min": self.u_min, "u_max": self.u_max, "anti_windup": self.anti_windup,
                "tracking_time": self.tracking_time, "peak_input": self.peak_input,
                "tuning": None if self.tuning is None else self.tuning.to_dict()}

    def __repr__(self):
        return (f"PIController(gain={self.gain!r}, integral_time={self.integral_time!r}, "
                f"anti_windup={self.anti_windup!r})")

    def _reset(self, y0, u0, x0):
        self._integral = u0
        self._pending = None
        self.n_input_capped = 0
        if self._evidence is not None:
            self._evidence.reset()

    def _compute(self, y_measured, r, x):
        error = r - y_measured
        v = self.gain * error + self._integral
        u_hi = self.u_max
        if self._evidence is not None and self._evidence.update(r, y_measured, self.u_last):
            u_hi = min(u_hi, max(self.peak_input, self.u_min))
            self.n_input_capped += v > u_hi
        self._pending = (error, v, u_hi)
        return float(np.clip(v, self.u_min, u_hi)), StepInfo()

    def _commit(self, u):
        if self._pending is None:  # failed step: the integrator is left alone
            return
        error, v, u_hi = self._pending
        self._pending = None
        increment = self.gain * self.dt / self.integral_time * error
        if self.anti_windup == "conditional":
            if (v > u_hi and increment > 0) or (v < self.u_min and increment < 0):
                increment = 0.0
        elif self.anti_windup == "back-calculation":
            increment += self.dt / self.tracking_time * (u - v)
        self._integral += increment
