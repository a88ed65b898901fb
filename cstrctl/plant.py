"""The continuous stirred tank reactor (CSTR) of the MATLAB NN predictive-control example.

States ``x = [h, Cb]`` (liquid level and product concentration), manipulated input
``u = w1`` (concentrated feed flow), output ``y = Cb``::

    dh/dt  = w1 + w2 - 0.2 sqrt(h)
    dCb/dt = (Cb1 - Cb) w1 / h + (Cb2 - Cb) w2 / h - k1 Cb / (1 + k2 Cb)**2

The dilute feed ``w2`` is constant (a disturbance input). Signals are time-first arrays.
:class:`SteadyStateMap` samples every steady state over the input range (its figure is
drawn by :mod:`cstrctl.plotting.plant`). See ``docs/design.md`` section 1.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np
from scipy.integrate import odeint
from scipy.optimize import brentq

from cstrctl._validate import as_float_array, check_finite_positive, check_int
from cstrctl.plotting.plant import steady_state_map_plot

__all__ = ["CSTR", "CSTRParams", "SteadyState", "SteadyStateMap"]

#: Outflow coefficient of the level equation (``0.2 sqrt(h)``).
OUTFLOW_COEFF = 0.2


@dataclass(frozen=True, kw_only=True)
class CSTRParams:
    """Physical parameters of the CSTR.

    Parameters
    ----------
    Cb1 : float, default=24.9
        Concentration of the concentrated feed ``w1`` (mol/l).
    Cb2 : float, default=0.1
        Concentration of the dilute feed ``w2`` (mol/l).
    k1, k2 : float, default=1.0
        Rate constants of the reaction term ``k1 Cb / (1 + k2 Cb)**2``.
    w2 : float, default=0.1
        Dilute feed flow (l/s), held constant.
    u_min, u_max : float, default=0.0, 4.0
        Bounds of the manipulated feed flow ``w1`` (l/s).
    h_min : float, default=1e-3
        Floor of the level used inside the equations: ``sqrt`` and the division by ``h``
        see ``max(h, h_min)``. It only guards the numerics (an integrator step that
        overshoots below zero): with ``w2 > 0`` the true level never falls below
        ``(w2 / 0.2)**2 = 0.25``. MATLAB's example clamps at 1.

    Raises
    ------
    ValueError
        If a rate constant, concentration, flow or ``h_min`` is not positive and finite,
        ``Cb2 >= Cb1``, or the input bounds are not ``0 <= u_min < u_max``.
    """

    Cb1: float = 24.9
    Cb2: float = 0.1
    k1: float = 1.0
    k2: float = 1.0
    w2: float = 0.1
    u_min: float = 0.0
    u_max: float = 4.0
    h_min: float = 1e-3

    def __post_init__(self):
        for name in ("Cb1", "Cb2", "k1", "k2", "w2", "h_min"):
            check_finite_positive(name, getattr(self, name))
        if not self.Cb2 < self.Cb1:
            raise ValueError(f"`Cb2` must be smaller than `Cb1`; got Cb2={self.Cb2}, "
                             f"Cb1={self.Cb1}.")
        for name in ("u_min", "u_max"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.floating, np.integer))
                    and np.isfinite(value)):
                raise ValueError(f"`{name}` must be a finite number; got {value!r}.")
        if not 0 <= self.u_min < self.u_max:
            raise ValueError("input bounds must satisfy 0 <= u_min < u_max; "
                             f"got u_min={self.u_min}, u_max={self.u_max}.")

    def replace(self, **changes) -> CSTRParams:
        """Return a copy with some fields changed (validated again).

        Parameters
        ----------
        **changes
            New values of fields (``Cb1=26.0``, ...).

        Returns
        -------
        CSTRParams

        Raises
        ------
        TypeError
            If a name is not a field.
        """
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise TypeError(f"unknown CSTRParams field(s): {sorted(unknown)}.")
        return dataclasses.replace(self, **changes)


def _batched_input(u, x):
    """`u` as one input per state of `x`: a scalar is broadcast, (n,) or (n, 1) reshaped."""
    w1 = np.asarray(u, dtype=float)
    if w1.size == 1:
        return np.broadcast_to(w1.reshape(()), x.shape[:-1])
    return w1.reshape(x.shape[:-1])


def _check_level(x0):
    if x0[0] <= 0:
        raise ValueError(f"`x0` must have a positive level h; got h={x0[0]}.")


@dataclass(frozen=True)
class SteadyState:
    """One steady state of the CSTR: level ``h``, concentration ``Cb`` at input ``w1``.

    Parameters
    ----------
    w1 : float
        Constant input (l/s).
    h : float
        Level.
    Cb : float
        Concentration (mol/l).
    """

    w1: float
    h: float
    Cb: float

    @property
    def x(self) -> np.ndarray:
        """The state vector ``[h, Cb]``."""
        return np.array([self.h, self.Cb])


class CSTR:
    """The CSTR plant: right-hand side, steady states, linearisation and simulation.

    Parameters
    ----------
    params : CSTRParams, optional
        Physical parameters; the MATLAB example's defaults when omitted.

    Examples
    --------
    >>> plant = CSTR()
    >>> ss = plant.steady_states(1.0)[0]
    >>> round(ss.h, 2), round(ss.Cb, 4)
    (30.25, 21.4764)
    >>> [round(w, 3) for w in plant.inputs_for_concentration(21.0)]
    [0.725, 2.67]
    """

    n_states = 2
    state_names = ("h", "Cb")

    def __init__(self, params: CSTRParams | None = None):
        if params is None:
            params = CSTRParams()
        if not isinstance(params, CSTRParams):
            raise TypeError(f"`params` must be a CSTRParams; got {type(params).__name__}.")
        self.params = params

    def __repr__(self):
        return f"CSTR({self.params!r})"

    # ----------------------------------------------------------------- dynamics
    def rhs(self, t, x, u):
        """Time derivative of the state.

        Parameters
        ----------
        t : float
            Time (s); unused, the plant is time invariant.
        x : array_like, shape (2,) or (n, 2)
            State ``[h, Cb]``, or a batch of states, time first.
        u : float or array_like, shape (n,) or (n, 1)
            Feed flow ``w1`` (l/s), one per state in the batch.

        Returns
        -------
        ndarray, same shape as `x`
            ``[dh/dt, dCb/dt]``.
        """
        x = np.asarray(x, dtype=float)
        w1 = _batched_input(u, x)
        p = self.params
        h = np.maximum(x[..., 0], p.h_min)
        cb = x[..., 1]
        dh = w1 + p.w2 - OUTFLOW_COEFF * np.sqrt(h)
        dcb = ((p.Cb1 - cb) * w1 + (p.Cb2 - cb) * p.w2) / h - p.k1 * cb / (1 + p.k2 * cb) ** 2
        return np.stack([dh, dcb], axis=-1)

    def jacobian(self, x, u):
        """Analytic Jacobians of :meth:`rhs` with respect to the state and the input.

        Parameters
        ----------
        x : array_like, shape (2,) or (n, 2)
            State ``[h, Cb]``.
        u : float or array_like, shape (n,)
            Feed flow ``w1``.

        Returns
        -------
        A : ndarray, shape (2, 2) or (n, 2, 2)
            ``d rhs / d x``.
        B : ndarray, shape (2, 1) or (n, 2, 1)
            ``d rhs / d w1``.

        Notes
        -----
        Where the level floor ``h_min`` is active the derivatives with respect to ``h`` are
        those of the clamped equations, that is zero.
        """
        x = np.asarray(x, dtype=float)
        w1 = _batched_input(u, x)
        p = self.params
        active = x[..., 0] > p.h_min
        h = np.maximum(x[..., 0], p.h_min)
        cb = x[..., 1]
        inflow = (p.Cb1 - cb) * w1 + (p.Cb2 - cb) * p.w2
        A = np.zeros((*x.shape[:-1], 2, 2))
        A[..., 0, 0] = np.where(active, -0.5 * OUTFLOW_COEFF / np.sqrt(h), 0.0)
        A[..., 1, 0] = np.where(active, -inflow / h**2, 0.0)
        A[..., 1, 1] = -(w1 + p.w2) / h - p.k1 * (1 - p.k2 * cb) / (1 + p.k2 * cb) ** 3
        B = np.zeros((*x.shape[:-1], 2, 1))
        B[..., 0, 0] = 1.0
        B[..., 1, 0] = (p.Cb1 - cb) / h
        return A, B

    # ----------------------------------------------------------- steady states
    def steady_states(self, w1) -> list[SteadyState]:
        """Every steady state at a constant input.

        Parameters
        ----------
        w1 : float
            Feed flow (l/s), ``w1 >= 0``.

        Returns
        -------
        list of SteadyState
            Sorted by decreasing ``Cb``: one below ``w1`` of about 3.61, three above.

        Notes
        -----
        The level settles at ``h = ((w1 + w2) / 0.2)**2``. With ``a = (Cb1 w1 + Cb2 w2)/h``
        and ``b = (w1 + w2)/h`` the concentration solves the cubic
        ``(a - b Cb)(1 + k2 Cb)**2 - k1 Cb = 0``; its real roots in ``[0, a/b]`` are kept
        and polished by Newton steps.
        """
        w1 = float(w1)
        if not (np.isfinite(w1) and w1 >= 0):
            raise ValueError(f"`w1` must be a finite number >= 0; got {w1}.")
        p = self.params
        h = ((w1 + p.w2) / OUTFLOW_COEFF) ** 2
        a = (p.Cb1 * w1 + p.Cb2 * p.w2) / h
        b = (w1 + p.w2) / h
        # (a - b c)(1 + 2 k2 c + k2^2 c^2) - k1 c, highest power first
        coeffs = [-b * p.k2**2, a * p.k2**2 - 2 * b * p.k2, 2 * a * p.k2 - b - p.k1, a]
        roots = np.roots(coeffs)
        roots = roots[np.abs(roots.imag) <= 1e-7 * (1 + np.abs(roots.real))].real

        def g(c):
            return (a - b * c) * (1 + p.k2 * c) ** 2 - p.k1 * c

        def dg(c):
            return -b * (1 + p.k2 * c) ** 2 + 2 * p.k2 * (a - b * c) * (1 + p.k2 * c) - p.k1

        states = []
        for c in np.sort(roots)[::-1]:
            for _ in range(3):
                slope = dg(c)
                if slope != 0:
                    c = c - g(c) / slope
            if -1e-12 <= c <= a / b + 1e-9:
                states.append(SteadyState(w1=w1, h=h, Cb=float(c)))
        return states

    def inputs_for_concentration(self, Cb) -> list[float]:
        """Constant inputs ``w1`` within the bounds whose steady state has concentration `Cb`.

        Parameters
        ----------
        Cb : float
            Wanted steady-state concentration (mol/l).

        Returns
        -------
        list of float
            Increasing; empty above the peak of the steady-state curve, two values between
            ``Cb_ss(u_max)`` and the peak.

        Notes
        -----
        With ``s = w1 + w2`` and ``h = (s / 0.2)**2`` the steady state of ``Cb`` is the
        quadratic ``R s**2 - 0.04 (Cb1 - Cb) s + 0.04 w2 (Cb1 - Cb2) = 0`` with
        ``R = k1 Cb / (1 + k2 Cb)**2``.
        """
        cb = float(Cb)
        if not (np.isfinite(cb) and cb > 0):
            raise ValueError(f"`Cb` must be a finite number > 0; got {cb}.")
        p = self.params
        c2 = OUTFLOW_COEFF**2
        rate = p.k1 * cb / (1 + p.k2 * cb) ** 2
        roots = np.roots([rate, -c2 * (p.Cb1 - cb), c2 * p.w2 * (p.Cb1 - p.Cb2)])
        roots = roots[np.abs(roots.imag) <= 1e-12 * (1 + np.abs(roots.real))].real
        w1 = np.sort(roots - p.w2)
        return [float(w) for w in w1 if p.u_min <= w <= p.u_max]

    def peak(self) -> SteadyState:
        """The maximum of the upper steady-state branch ``Cb_ss(w1)`` (about 21.666 at 1.434).

        Notes
        -----
        At the peak the quadratic of :meth:`inputs_for_concentration` has a double root, so
        its discriminant ``0.04**2 (Cb1 - Cb)**2 - 0.16 R w2 (Cb1 - Cb2)`` is zero; it is
        solved for ``Cb`` by Brent's method.
        """
        p = self.params
        c2 = OUTFLOW_COEFF**2

        def discriminant(cb):
            rate = p.k1 * cb / (1 + p.k2 * cb) ** 2
            return c2**2 * (p.Cb1 - cb) ** 2 - 4 * rate * c2 * p.w2 * (p.Cb1 - p.Cb2)

        # any steady state on the upper branch has a non-negative discriminant
        lower = self.steady_states(1.0)[0].Cb
        cb = brentq(discriminant, lower, p.Cb1, xtol=1e-14)
        rate = p.k1 * cb / (1 + p.k2 * cb) ** 2
        s = c2 * (p.Cb1 - cb) / (2 * rate)
        return SteadyState(w1=s - p.w2, h=(s / OUTFLOW_COEFF) ** 2, Cb=cb)

    # ---------------------------------------------------------- linearisation
    def linearize(self, x, u):
        """Continuous-time linearisation ``dx = A dx + B du``, ``dy = C dx``.

        Parameters
        ----------
        x : array_like, shape (2,)
            Operating state ``[h, Cb]``.
        u : float
            Operating input ``w1``.

        Returns
        -------
        control.StateSpace
            Continuous-time system with input ``w1``, states ``h, Cb`` and output ``Cb``.
        """
        import control  # python-control only when linearising (its import takes 0.5 s)

        x = as_float_array("x", x, shape=(2,))
        A, B = self.jacobian(x, float(u))
        return control.ss(A, B, [[0.0, 1.0]], [[0.0]], inputs=["w1"], outputs=["Cb"],
                          states=list(self.state_names))

    def linearize_discrete(self, x, u, dt):
        """Zero-order-hold discretisation of :meth:`linearize` at sample time `dt`.

        Parameters
        ----------
        x : array_like, shape (2,)
            Operating state ``[h, Cb]``.
        u : float
            Operating input ``w1``.
        dt : float
            Sample time (s).

        Returns
        -------
        control.StateSpace
            Discrete-time system with sample time `dt`.
        """
        check_finite_positive("dt", dt)
        return self.linearize(x, u).sample(dt, method="zoh")

    def nonlinear_system(self, name="cstr"):
        """The plant as a python-control ``NonlinearIOSystem`` (input ``w1``, output ``Cb``).

        Parameters
        ----------
        name : str, default='cstr'
            Name of the system.

        Returns
        -------
        control.NonlinearIOSystem
        """
        import control  # python-control only when building the system (0.5 s to import)

        def updfcn(t, x, u, params):
            return self.rhs(t, x, u[0])

        def outfcn(t, x, u, params):
            return x[1:2]

        return control.nlsys(updfcn, outfcn, inputs=["w1"], outputs=["Cb"],
                             states=list(self.state_names), name=name)

    # -------------------------------------------------------------- simulation
    def simulate(self, x0, u, dt, *, rtol=1e-12, atol=1e-14):
        """Simulate with a zero-order hold on the input.

        Parameters
        ----------
        x0 : array_like, shape (2,)
            Initial state ``[h, Cb]``.
        u : array_like, shape (n_samples,) or (n_samples, 1)
            Input samples; ``u[k]`` is held over ``[k dt, (k+1) dt)``.
        dt : float
            Sample time (s).
        rtol, atol : float, default=1e-12, 1e-14
            Tolerances of the integrator (LSODA through :func:`scipy.integrate.odeint`).

        Returns
        -------
        ndarray, shape (n_samples + 1, 2)
            The state at ``t = k dt`` for ``k = 0 .. n_samples``.

        Notes
        -----
        Each stretch of equal consecutive inputs is integrated in one solver call, so a
        random-step signal costs one call per step, not per sample. The integrator sees a
        scalar form of :meth:`rhs` (plain floats): on two states numpy's per-call overhead
        would dominate. Against a per-sample DOP853 reference at ``rtol=1e-12`` the states
        agree to about 1e-9 over 8000 samples of random steps.
        """
        x0 = as_float_array("x0", x0, shape=(2,))
        u = as_float_array("u", u, shape=(None,), allow_column=True)
        check_finite_positive("dt", dt)
        _check_level(x0)
        x = np.empty((u.size + 1, 2))
        x[0] = x0
        if u.size == 0:
            return x
        change = np.flatnonzero(np.diff(u)) + 1
        starts = np.concatenate([[0], change])
        stops = np.concatenate([change, [u.size]])
        for start, stop in zip(starts, stops, strict=True):
            x[start + 1: stop + 1] = self._integrate(x[start], u[start], dt, stop - start,
                                                     rtol, atol)
        return x

    def step(self, x, u, dt, *, rtol=1e-12, atol=1e-14):
        """The state one sample `dt` after `x` with the input `u` held constant.

        The same as ``simulate(x, [u], dt)[1]`` (same checks, same integrator call), without
        the bookkeeping of a whole input sequence: the closed-loop runner calls it every
        sample.

        Parameters
        ----------
        x : array_like, shape (2,)
            State ``[h, Cb]`` now.
        u : float
            Feed flow ``w1`` (l/s) held over the sample.
        dt : float
            Sample time (s).
        rtol, atol : float, default=1e-12, 1e-14
            Tolerances of the integrator.

        Returns
        -------
        ndarray, shape (2,)
            The state at ``t + dt``.
        """
        x0 = as_float_array("x0", x, shape=(2,))
        if not isinstance(u, numbers.Real):  # arrays, lists: the general route
            return self.simulate(x0, [u], dt, rtol=rtol, atol=atol)[1]
        w1 = float(u)
        if not math.isfinite(w1):
            raise ValueError("`u` must be finite; got NaN or inf.")
        check_finite_positive("dt", dt)
        _check_level(x0)
        return self._integrate(x0, w1, dt, 1, rtol, atol)[0]

    def _integrate(self, x0, w1, dt, n_steps, rtol, atol):
        fun = self._rhs(float(w1))
        t_eval = (0.0, dt) if n_steps == 1 else dt * np.arange(n_steps + 1)
        x, info = odeint(fun, x0, t_eval, rtol=rtol, atol=atol, tfirst=True,
                         full_output=True, mxstep=100_000)
        if info["message"] != "Integration successful.":
            raise RuntimeError(f"integration failed at x0={x0}, w1={w1}: {info['message']}")
        return x[1:]

    def _rhs(self, w1):
        """The right-hand side ``f(t, x)`` with the input `w1` held, for ``odeint``.

        The parameters are bound as local floats and the state is read with one
        ``tolist``: the integrator calls it about 17 times a sample, and attribute and
        numpy-scalar reads were a third of a closed loop's plant time. The arithmetic is
        the model's equations term for term (the same rounding as written out).
        """
        p = self.params
        inflow, w2, cb1, cb2, k1, k2 = w1 + p.w2, p.w2, p.Cb1, p.Cb2, p.k1, p.k2
        h_min, outflow = p.h_min, OUTFLOW_COEFF

        def fun(t, x):
            h, cb = x.tolist()
            if h < h_min:
                h = h_min
            return (inflow - outflow * math.sqrt(h),
                    ((cb1 - cb) * w1 + (cb2 - cb) * w2) / h - k1 * cb / (1 + k2 * cb) ** 2)

        return fun


@dataclass(frozen=True, kw_only=True, eq=False)
class SteadyStateMap:
    """Every steady state of the plant over the input range, with the peak and the gain.

    Parameters
    ----------
    w1 : ndarray, shape (n_points,)
        Inputs (l/s).
    Cb : ndarray, shape (n_points, 3)
        Steady-state concentrations sorted by decreasing value (NaN where a branch does not
        exist: one steady state below ``w1`` of about 3.61, three above).
    gain : ndarray, shape (n_points,)
        Steady-state gain ``dCb_ss/dw1`` of the upper branch.
    peak : SteadyState
        Maximum of the upper branch, where the gain changes sign.

    Examples
    --------
    >>> m = SteadyStateMap.from_plant(CSTR(), n_points=50)
    >>> round(m.peak.Cb, 3), m.Cb.shape
    (21.666, (50, 3))
    """

    w1: object
    Cb: object
    gain: object
    peak: object

    @classmethod
    def from_plant(cls, plant, n_points=400):
        """Sample the steady states of `plant` on its input range.

        Parameters
        ----------
        plant : CSTR
            The plant; its ``u_min`` (at least 1e-3) to ``u_max`` are sampled.
        n_points : int, default=400
            Number of inputs, evenly spaced.

        Returns
        -------
        SteadyStateMap
        """
        n_points = check_int("n_points", n_points, minimum=2)
        p = plant.params
        w1 = np.linspace(max(p.u_min, 1e-3), p.u_max, n_points)
        Cb = np.full((n_points, 3), np.nan)
        for i, w in enumerate(w1):
            values = [s.Cb for s in plant.steady_states(w)][:3]
            Cb[i, :len(values)] = values
        gain = np.gradient(Cb[:, 0], w1)
        return cls(w1=w1, Cb=Cb, gain=gain, peak=plant.peak())

    def summary(self):
        """One readable line: the peak and the gain at both ends of the input range.

        Returns
        -------
        str
        """
        return (f"SteadyStateMap: peak Cb = {self.peak.Cb:.4f} mol/l at w1 = "
                f"{self.peak.w1:.4f} l/s; gain {self.gain[0]:+.3g} at w1 = {self.w1[0]:.3g}, "
                f"{self.gain[-1]:+.3g} at w1 = {self.w1[-1]:.3g}")

    def plot(self):
        """Steady-state concentration (all branches) and gain against ``w1``.

        Delegates to :func:`cstrctl.plotting.plant.steady_state_map_plot`.

        Returns
        -------
        matplotlib.figure.Figure
        """
        return steady_state_map_plot(self)
