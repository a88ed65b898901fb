"""State and disturbance estimators, apart from the controllers that use them.

- :class:`DisturbanceKalmanFilter`: the linear MPC's steady-state Kalman filter on the
  linearised plant augmented with a constant output disturbance ``d``; it makes the
  linear MPC offset-free from the Cb measurement alone.
- :class:`NoBias`, :class:`OneStepBias`, :class:`ParallelModelBias`,
  :class:`ModelKalmanFilter`: the NNMPC's output-bias corrections ``'none'``,
  ``'one-step'``, ``'parallel'`` and ``'kalman'`` (see
  :class:`~cstrctl.controllers.NNMPCConfig`), a constant ``d`` added to every prediction;
  :class:`InputDisturbanceFilter` (``'input-kalman'``) adds an input disturbance
  ``d_u``, added to the model's inputs, that the model's own dynamics carry into the
  predictions.

Each estimator is reset at the start of a run, corrected with each measurement and
advanced with each applied input, as do-mpc keeps its estimators in ``do_mpc/estimator/``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from cstrctl._constants import BIAS_CORRECTIONS
from cstrctl.controllers._history import push
from cstrctl.narx._steady import model_steady_state_map

__all__ = ["MAX_INPUT_OFFSET", "MIN_INPUT_SENSITIVITY", "DisturbanceKalmanFilter",
           "InputDisturbanceFilter", "ModelKalmanFilter", "NoBias", "OneStepBias",
           "ParallelModelBias", "bias_estimator", "random_walk_gains", "trend_gains"]

#: Smallest one-step sensitivity ``dy(k+1)/du(k)`` ((mol/l) / (l/s)) by which
#: :class:`InputDisturbanceFilter` divides an output increment to make it an input; the
#: plant's is 0.0026-0.33 over ``0 <= w1 <= 4`` (0.023 at ``w1 = 1``).
MIN_INPUT_SENSITIVITY = 1e-3

#: Largest input disturbance ``|d_u|`` (l/s) :class:`InputDisturbanceFilter` estimates; ``d``
#: takes what it cannot explain. Unbounded, ``d_u`` ran away where the model cannot explain
#: an offset by its input (Cb1 x1.2 on the low-input branch: ``d_u`` 440 l/s, the model far
#: outside its data, the loop pinned at 21.5 with offset 11.5).
MAX_INPUT_OFFSET = 0.5


class DisturbanceKalmanFilter:
    """Steady-state Kalman filter of the deviations ``[dx; d]`` with an output disturbance.

    The model ``dx(k+1) = A dx(k) + B (u(k) - u_op)``, ``d(k+1) = d(k)``,
    ``y(k) = y_op + C dx(k) + d(k)`` with process noise on both states and on ``d``.

    Parameters
    ----------
    A : ndarray, shape (2, 2)
        Discrete state matrix of the deviations.
    B : ndarray, shape (2,)
        Discrete input vector.
    C : ndarray, shape (2,)
        Output row.
    u_op, y_op : float
        Operating input and output the deviations are taken from.
    state_noise : float
        Process-noise variance of each plant state.
    disturbance_noise : float
        Variance of the random-walk output disturbance; larger tracks model error faster.
    measurement_noise : float
        Variance of the measurement noise.

    Attributes
    ----------
    gain : ndarray, shape (3,)
        Filter gain on the innovation, for ``[dh, dCb, d]``.
    dx : ndarray, shape (2,)
        State deviation estimate (zero until :meth:`reset`).
    d : float
        Output disturbance estimate.

    Notes
    -----
    The gain comes from the discrete Riccati equation of the augmented model
    (``control.dlqe``) and is applied in the filtered ("current estimate") form
    ``P C^T (C P C^T + R)^-1``: :meth:`correct` with each measurement, then
    :meth:`predict` with the input applied.
    """

    def __init__(self, A, B, C, *, u_op, y_op, state_noise, disturbance_noise,
                 measurement_noise):
        import control  # python-control only to compute the gain (slow to import)

        self.A, self.B, self.C = A, B, C
        self.u_op, self.y_op = u_op, y_op
        Aa = np.block([[A, np.zeros((2, 1))], [np.zeros((1, 2)), np.ones((1, 1))]])
        Ca = np.concatenate([C, [1.0]])[None, :]
        Q = np.diag([state_noise, state_noise, disturbance_noise])
        R = np.array([[measurement_noise]])
        _, P, _ = control.dlqe(Aa, np.eye(3), Ca, Q, R)
        P = np.asarray(P, dtype=float)
        self.gain = (P @ Ca.T / (Ca @ P @ Ca.T + R))[:, 0]
        self.dx = np.zeros(2)
        self.d = 0.0

    def reset(self, y0, u0):
        """Start at the model's steady state for `u0`, the disturbance explaining `y0`.

        Parameters
        ----------
        y0 : float
            The first measured output.
        u0 : float
            The input applied before the run.
        """
        self.dx = np.linalg.solve(np.eye(2) - self.A, self.B * (u0 - self.u_op))
        self.d = y0 - self.y_op - self.C @ self.dx

    def correct(self, y_measured):
        """Update the estimates with the measurement `y_measured`.

        Parameters
        ----------
        y_measured : float
            The output measured at this sample.
        """
        innovation = y_measured - (self.y_op + self.C @ self.dx + self.d)
        self.dx = self.dx + self.gain[:2] * innovation
        self.d = self.d + self.gain[2] * innovation

    def predict(self, u):
        """Advance the estimates one sample with the applied input `u`.

        Parameters
        ----------
        u : float
            The input applied over the coming sample.
        """
        self.dx = self.A @ self.dx + self.B * (u - self.u_op)


def _held_input_prediction(estimator, context, y_past, u_past, u, n):
    """The estimator model's predictions with the input `u` held, `n` or more samples ahead.

    Parameters
    ----------
    estimator : OneStepBias
        The estimator, with its ``model``, ``start`` and ``inputs``.
    context : HorizonContext or None
        A context prepared from ``estimator.start(y_past)`` and
        ``estimator.inputs(u_past)`` (:meth:`~cstrctl.narx.NARXModel.prepare_horizon`),
        predicting over its own horizon (at least `n`); None predicts `n` samples from
        scratch.
    y_past : ndarray
        Measured outputs, most recent last.
    u_past : ndarray
        Applied inputs, most recent last.
    u : float
        The input held over the predictions.
    n : int
        Samples ahead needed.

    Returns
    -------
    yhat : ndarray, shape (N,)
        Predictions, ``N >= n``.
    dyhat_du : ndarray, shape (N, N)
        Their derivatives with respect to the held inputs.
    """
    if context is not None and context.n_future >= n:
        return context.predict(np.full(context.n_future, u))
    return estimator.model.predict_horizon(estimator.start(y_past), estimator.inputs(u_past),
                                           np.full(n, u))


#: Step (l/s) of the search for the input at which a model's steady state is the first
#: measurement (:func:`_rest_start`).
_REST_SEARCH_STEP = 0.05

#: Largest ``|steady state - y0|`` (mol/l) at which a refined crossing is taken as one (a
#: Newton solve that jumps to another branch changes the sign without a crossing).
_REST_TOLERANCE = 1e-6


class _Rest(NamedTuple):
    """Where a plant at rest puts the model (:func:`_rest_start`); all None where the
    plant is not taken to be at rest."""

    offset: float | None     # input offset d_u at which the model rests at y0
    y_offset: float | None   # the model's steady state on u0 + offset
    y_input: float | None    # the model's steady state on u0 (None: no stable one)


def _rest_output(model, u, y0):
    """The stable steady state of the model on the constant input `u` that Newton reaches
    from `y0` (:func:`~cstrctl.narx._steady.model_steady_state_map`), or None."""
    y_rest = model_steady_state_map(model, np.array([float(u)]), y0)[0]
    return float(y_rest) if np.isfinite(y_rest) else None


def _rest_start(model, u0, y0):
    """Where a plant at rest on `u0` with the output `y0` puts the model.

    The model's steady-state map is searched outwards from `u0` on both sides in steps of
    :data:`_REST_SEARCH_STEP`, up to :data:`MAX_INPUT_OFFSET`, for the first pair of
    neighbouring inputs whose steady states lie on either side of `y0` (near the peak the
    map is not monotonic: the crossing found first, nearest `u0` to within a step, is on
    the branch the plant rests on; a pair with an input where the model has no stable
    steady state brackets nothing), refined by ``scipy.optimize.brentq`` and kept if the
    model's steady state there is within :data:`_REST_TOLERANCE` of `y0`. The inputs
    ``u0 + d_u`` may leave the input range (an input disturbance may).

    Parameters
    ----------
    model : NARXModel or compatible
        The prediction model.
    u0 : float or None
        The input before the run (None: unknown, the plant not taken to be at rest).
    y0 : float
        The first measured output.

    Returns
    -------
    _Rest
        ``offset``, the steady state there and the steady state on `u0` (None where the
        model has no stable one); all None if no crossing is found.
    """
    if u0 is None:
        return _Rest(None, None, None)
    from scipy.optimize import brentq  # scipy.optimize only here (slow to import)

    def gap(d):
        y_rest = _rest_output(model, u0 + d, y0)
        return math.nan if y_rest is None else y_rest - y0

    def refined(d_a, g_a, d_b, g_b):
        """The crossing between two searched offsets, ``(d, gap(d))``, or None."""
        if g_b == 0.0:              # g_a is not: the search would have stopped there
            return d_b, 0.0
        if not g_a * g_b < 0.0:     # same sign, or a NaN: no bracket
            return None
        try:
            d = float(brentq(gap, min(d_a, d_b), max(d_a, d_b), xtol=1e-10))
        except ValueError:          # no stable steady state inside the bracket
            return None
        g = gap(d)
        return (d, g) if abs(g) <= _REST_TOLERANCE else None

    g0 = gap(0.0)
    y_input = None if math.isnan(g0) else y0 + g0
    if g0 == 0.0:                   # the model rests at y0 on u0 itself
        return _Rest(0.0, y0, y_input)
    last = {1: (0.0, g0), -1: (0.0, g0)}
    for i in range(1, round(MAX_INPUT_OFFSET / _REST_SEARCH_STEP) + 1):
        for side in (1, -1):
            d = side * i * _REST_SEARCH_STEP
            g = gap(d)
            found = refined(*last[side], d, g)
            last[side] = (d, g)
            if found is not None:
                return _Rest(found[0], y0 + found[1], y_input)
    return _Rest(None, None, None)


class NoBias:
    """No output-bias correction (``'none'``): predictions start from the measured outputs.

    Attributes
    ----------
    bias : float
        Always 0.
    offsets_the_model : bool
        Whether ``bias`` is an offset of the model's own (free-run) outputs from the
        plant's, so that it also shifts the model's steady-state map (the peak guard).
    """

    bias = 0.0
    input_offset = 0.0
    offsets_the_model = False

    def reset(self, y0, u0=None):
        """Start a run (nothing to reset).

        Parameters
        ----------
        y0 : float
            The first measured output.
        u0 : float, optional
            The input before the run, the plant at rest on it (read by the estimators
            that run the model beside the plant).
        """

    def correct(self, y_measured):
        """Take the measurement (ignored).

        Parameters
        ----------
        y_measured : float
            The output measured at this sample.
        """

    def start(self, y_past):
        """The output history the predictions start from: the measured one.

        Parameters
        ----------
        y_past : ndarray, shape (n_output_lags,)
            Measured outputs, most recent last.

        Returns
        -------
        ndarray
            `y_past`.
        """
        return y_past

    def inputs(self, u_past):
        """The input history the predictions start from: the applied one.

        Parameters
        ----------
        u_past : ndarray
            Applied inputs, most recent last.

        Returns
        -------
        ndarray
            `u_past`.
        """
        return u_past

    def predict(self, y_past, u_past, u, context=None):
        """Advance one sample with the applied input `u` (nothing to do).

        Parameters
        ----------
        y_past : ndarray, shape (n_output_lags,)
            Measured outputs, most recent last.
        u_past : ndarray
            Past inputs before `u`, most recent last.
        u : float
            The input applied over the coming sample.
        context : HorizonContext, optional
            The controller's solve of this sample, prepared from ``start(y_past)`` and
            ``inputs(u_past)`` (:meth:`~cstrctl.narx.NARXModel.prepare_horizon`): the
            estimators that predict reuse its past instead of preparing it again.
        """


class OneStepBias(NoBias):
    """``d = y(k) - yhat(k | k-1)``: the measurement minus the model's one-step prediction.

    Predictions still start from the measured outputs. It removes a constant one-step
    error but not an error that grows along the recursion, so some offset can remain.

    Parameters
    ----------
    model : NARXModel or compatible
        The prediction model, with ``predict_horizon(y_past, u_past, u_future)``.

    Attributes
    ----------
    bias : float
        The bias estimate ``d`` (0 until the second measurement).
    y_next : float or None
        The one-step prediction of the next measurement.
    """

    def __init__(self, model):
        self.model = model
        self.bias = 0.0
        self.y_next = None

    def reset(self, y0, u0=None):
        """Start a run: no prediction of the first measurement, no bias.

        Parameters
        ----------
        y0 : float
            The first measured output.
        u0 : float, optional
            Unused (predictions start from the measured outputs).
        """
        self.bias = 0.0
        self.y_next = None

    def correct(self, y_measured):
        """Set the bias from the measurement and the last one-step prediction of it.

        Parameters
        ----------
        y_measured : float
            The output measured at this sample.
        """
        if self.y_next is not None:
            self.bias = y_measured - self.y_next

    def predict(self, y_past, u_past, u, context=None):
        """Predict the next measurement from the histories and the applied input `u`.

        Parameters
        ----------
        y_past : ndarray, shape (n_output_lags,)
            Measured outputs, most recent last.
        u_past : ndarray
            Past inputs before `u`, most recent last.
        u : float
            The input applied over the coming sample.
        context : HorizonContext, optional
            As :meth:`NoBias.predict`.
        """
        # one-step prediction of the next output from the model's start, no bias
        yhat, _ = _held_input_prediction(self, context, y_past, u_past, u, 1)
        self.y_next = float(yhat[0])


class ParallelModelBias(OneStepBias):
    """Internal-model control: the model runs in free run beside the plant.

    Predictions start from the model's own outputs and ``d = y(k) - y_model(k)``.
    Offset-free at any steady state the model reaches, whatever its gain error; needs a
    model that is stable in free run.

    Parameters
    ----------
    model : NARXModel or compatible
        The prediction model, with ``predict_horizon(y_past, u_past, u_future)``.
    n_output_lags : int
        Length of the model's output history.

    Attributes
    ----------
    bias : float
        The bias estimate ``d``.
    y_model : ndarray, shape (n_output_lags,)
        The model's own outputs on the applied inputs, most recent last.
    y_next : float or None
        The model's output at the next sample.
    """

    offsets_the_model = True

    def __init__(self, model, n_output_lags):
        super().__init__(model)
        self.n_output_lags = n_output_lags
        self.y_model = None

    def reset(self, y0, u0=None):
        """Start the parallel model at rest, the bias its offset from `y0`.

        Parameters
        ----------
        y0 : float
            The first measured output.
        u0 : float, optional
            The input before the run. Where `y0` is a steady state of the model on an
            input within :data:`MAX_INPUT_OFFSET` of `u0` (the plant taken to be at rest
            on `u0`), the model starts at rest at its own steady state on `u0` nearest
            `y0`, ``y_rest``, and ``d = y0 - y_rest``, so a plant at rest stays so in the
            predictions whatever the model's steady-state error. Otherwise (or without
            `u0`) the model starts at `y0` with ``d = 0``.
        """
        self._start(y0, _rest_start(self.model, u0, y0).y_input)

    def _start(self, y0, y_rest):
        """Start the model at rest at `y_rest` (at `y0` if None), ``d = y0 - y_rest``."""
        start = float(y0) if y_rest is None else y_rest
        self.y_model = np.full(self.n_output_lags, start)
        OneStepBias.reset(self, y0)
        self.bias = float(y0) - start

    def correct(self, y_measured):
        """Set the bias from the measurement and the parallel model's output.

        Parameters
        ----------
        y_measured : float
            The output measured at this sample.
        """
        self.bias = y_measured - self.y_model[-1]

    def start(self, y_past):
        """The output history the predictions start from: the model's own.

        Parameters
        ----------
        y_past : ndarray, shape (n_output_lags,)
            Measured outputs (unused).

        Returns
        -------
        ndarray, shape (n_output_lags,)
            :attr:`y_model`.
        """
        return self.y_model

    def predict(self, y_past, u_past, u, context=None):
        """Run the parallel model one sample on the applied input `u`.

        Parameters
        ----------
        y_past : ndarray, shape (n_output_lags,)
            Measured outputs (unused).
        u_past : ndarray
            Past inputs before `u`, most recent last.
        u : float
            The input applied over the coming sample.
        context : HorizonContext, optional
            As :meth:`NoBias.predict`.
        """
        super().predict(y_past, u_past, u, context)
        push(self.y_model, self.y_next)


def random_walk_gains(state_noise, disturbance_noise, measurement_noise):
    """Steady-state Kalman gains of ``y = s + d + v`` with ``s`` and ``d`` random walks.

    Parameters
    ----------
    state_noise : float
        Variance per sample of the random walk of the model-output correction ``s``.
    disturbance_noise : float
        Variance per sample of the random walk of the output disturbance ``d``.
    measurement_noise : float
        Variance of the measurement noise ``v``.

    Returns
    -------
    tuple of float
        ``(state_gain, disturbance_gain)``, the share of the innovation added to ``s`` and
        to ``d``.

    Notes
    -----
    Only ``s + d`` is observed; it is a random walk of variance ``q = q_s + q_d``, whose
    scalar Riccati equation ``p^2 - q p - q r = 0`` gives the prior variance
    ``p = (q + sqrt(q^2 + 4 q r)) / 2`` and the gain ``K = p / (p + r)``. The innovation
    is shared in proportion to the variances: ``K q_s / q`` to ``s``, ``K q_d / q`` to
    ``d``.
    """
    q = state_noise + disturbance_noise
    p = 0.5 * (q + np.sqrt(q * q + 4.0 * q * measurement_noise))
    gain = p / (p + measurement_noise)
    return gain * state_noise / q, gain * disturbance_noise / q


class ModelKalmanFilter(ParallelModelBias):
    """``'kalman'``: the model in free run, corrected by a filter of the measurement noise.

    The state is the model's output history ``y_model`` (the noise-free output the model
    explains) and an output disturbance ``d``. Each measurement corrects the newest
    model output by ``state_gain`` times the innovation ``e = y - (y_model + d)`` and
    ``d`` by ``disturbance_gain`` times it; the model then runs one sample on the applied
    input. Predictions start from ``y_model`` and add ``d``: the measurement noise reaches
    the plans only through the gains, and ``d`` integrates the innovation, so the loop is
    offset-free at any steady state the model reaches (as ``'parallel'``, which is the
    case ``state_gain = 0``, ``disturbance_gain = 1``).

    Parameters
    ----------
    model : NARXModel or compatible
        The prediction model, with ``predict_horizon(y_past, u_past, u_future)``.
    n_output_lags : int
        Length of the model's output history.
    state_gain, disturbance_gain : float
        Shares of the innovation added to the newest model output and to ``d``
        (:func:`random_walk_gains`).

    Attributes
    ----------
    bias : float
        The disturbance estimate ``d``.
    y_model : ndarray, shape (n_output_lags,)
        The corrected model outputs, most recent last.
    y_next : float or None
        The model's output at the next sample.
    """

    def __init__(self, model, n_output_lags, state_gain, disturbance_gain):
        super().__init__(model, n_output_lags)
        self.state_gain = state_gain
        self.disturbance_gain = disturbance_gain

    def correct(self, y_measured):
        """Correct the newest model output and ``d`` with the innovation.

        Parameters
        ----------
        y_measured : float
            The output measured at this sample.
        """
        innovation = y_measured - self.y_model[-1] - self.bias
        self.y_model[-1] += self.state_gain * innovation
        self.bias += self.disturbance_gain * innovation


def trend_gains(state_noise, input_disturbance_noise, disturbance_noise, measurement_noise):
    """Steady-state Kalman gains of ``y = s + d + v`` with ``s`` integrating a drift ``w``.

    The model: ``s(k+1) = s(k) + w(k) + e_s``, ``w(k+1) = w(k) + e_w``,
    ``d(k+1) = d(k) + e_d``, ``y(k) = s(k) + d(k) + v(k)``; ``w`` is the output increment
    per sample that an input disturbance causes (``b d_u``, see
    :class:`InputDisturbanceFilter`).

    Parameters
    ----------
    state_noise : float
        Variance per sample of ``e_s``, the random walk of the model-output correction.
    input_disturbance_noise : float
        Variance per sample of ``e_w``, the random walk of the drift ``w`` ((mol/l)^2).
    disturbance_noise : float
        Variance per sample of ``e_d``, the random walk of the output disturbance.
    measurement_noise : float
        Variance of the measurement noise ``v``.

    Returns
    -------
    tuple of float
        ``(state_gain, drift_gain, disturbance_gain)``: the shares of the innovation added
        to ``s``, to ``w`` and to ``d``.

    Notes
    -----
    Only ``c = s + d`` is observed: ``c(k+1) = c(k) + w(k)`` plus a random walk of variance
    ``q = q_s + q_d`` is the local linear trend model, observable from ``y``. Its gain
    ``[K_c, K_w] = P C^T / (C P C^T + r)`` comes from the discrete Riccati equation of
    ``A = [[1, 1], [0, 1]]``, ``C = [1, 0]`` (``scipy.linalg.solve_discrete_are``), and
    ``K_c`` is shared as in :func:`random_walk_gains`. With ``input_disturbance_noise =
    0`` the gains are those of :func:`random_walk_gains` and ``K_w = 0``.
    """
    if input_disturbance_noise == 0.0:
        state_gain, disturbance_gain = random_walk_gains(state_noise, disturbance_noise,
                                                         measurement_noise)
        return state_gain, 0.0, disturbance_gain
    from scipy.linalg import solve_discrete_are  # scipy.linalg only here (slow to import)

    q = state_noise + disturbance_noise
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    C = np.array([[1.0, 0.0]])
    P = solve_discrete_are(A.T, C.T, np.diag([q, input_disturbance_noise]),
                           np.array([[measurement_noise]]))
    gain = (P @ C.T / (C @ P @ C.T + measurement_noise))[:, 0]
    return gain[0] * state_noise / q, gain[1], gain[0] * disturbance_noise / q


class InputDisturbanceFilter(ModelKalmanFilter):
    """``'input-kalman'``: :class:`ModelKalmanFilter` plus a disturbance on the input.

    The model runs beside the plant on the applied inputs plus an input disturbance
    ``d_u`` (``u + d_u``, as a change of the feed ``Cb1`` or of ``w2`` acts on ``Cb``), so
    the predictions carry its effect through the model's own dynamics instead of holding
    the present offset constant. Each measurement's innovation ``e = y - (y_model + d)``
    corrects the newest model output, the output disturbance ``d`` and ``d_u`` by
    ``drift_gain e / b``, ``b`` the model's sensitivity ``dy(k+1+nk)/du(k)`` at the last
    step (``nk`` its input delay; at least :data:`MIN_INPUT_SENSITIVITY` in size, its sign
    kept): the filter estimates the drift
    ``w = b d_u`` of the output the disturbance causes (:func:`trend_gains`) and turns it
    into an input, at most :data:`MAX_INPUT_OFFSET` in size. ``d`` keeps the loop
    offset-free where ``d_u`` cannot explain an offset (at the peak, the steady-state gain
    is zero).

    Parameters
    ----------
    model : NARXModel or compatible
        The prediction model, with ``predict_horizon(y_past, u_past, u_future)``.
    n_output_lags : int
        Length of the model's output history.
    n_input_history : int
        Length of the model's input history.
    state_gain, drift_gain, disturbance_gain : float
        Shares of the innovation added to the newest model output, to the drift ``w`` and
        to ``d`` (:func:`trend_gains`).
    retention : float, default=1.0
        Share of ``d_u`` kept from one sample to the next: below 1, ``d_u`` decays and
        ``d`` takes over a lasting offset (``d_u`` then explains transients only).

    Attributes
    ----------
    bias : float
        The output disturbance estimate ``d``.
    input_offset : float
        The input disturbance estimate ``d_u`` (l/s), added to the planned inputs.
    y_model : ndarray, shape (n_output_lags,)
        The corrected model outputs, most recent last.
    sensitivity : float or None
        The model's last one-step sensitivity ``b`` (None before the first step).
    """

    def __init__(self, model, n_output_lags, n_input_history, state_gain, drift_gain,
                 disturbance_gain, retention=1.0):
        super().__init__(model, n_output_lags, state_gain, disturbance_gain)
        self.n_input_history = n_input_history
        self.drift_gain = drift_gain
        self.retention = retention
        self.input_offset = 0.0
        self.sensitivity = None
        self._offsets = None   # d_u at each past input, most recent last

    def reset(self, y0, u0=None):
        """Start the model at rest, its steady-state offset an input disturbance.

        Parameters
        ----------
        y0 : float
            The first measured output.
        u0 : float, optional
            The input before the run, as in :meth:`ParallelModelBias.reset`; where the
            plant is taken to be at rest on it, ``d_u`` starts at the offset to the
            nearest input on which the model rests at `y0`, the model at rest there and
            ``d = 0`` (:func:`_rest_start`). With ``retention < 1`` (a decaying ``d_u``)
            the offset goes to ``d`` as in :class:`ParallelModelBias`: a decaying start
            would drift.
        """
        rest = _rest_start(self.model, u0, y0)
        in_input = rest.offset is not None and self.retention == 1.0
        self._start(y0, rest.y_offset if in_input else rest.y_input)
        self.input_offset = rest.offset if in_input else 0.0
        self.sensitivity = None
        self._offsets = np.full(self.n_input_history, self.input_offset)

    def correct(self, y_measured):
        """Correct the newest model output, ``d`` and ``d_u`` with the innovation.

        Parameters
        ----------
        y_measured : float
            The output measured at this sample.
        """
        innovation = y_measured - self.y_model[-1] - self.bias
        super().correct(y_measured)
        if self.sensitivity is not None:  # at least MIN_INPUT_SENSITIVITY, its sign kept
            b = math.copysign(max(abs(self.sensitivity), MIN_INPUT_SENSITIVITY),
                              self.sensitivity)
            offset = self.input_offset + self.drift_gain * innovation / b
            self.input_offset = min(max(offset, -MAX_INPUT_OFFSET), MAX_INPUT_OFFSET)

    def inputs(self, u_past):
        """The model's input history: the applied inputs plus ``d_u`` at each of them.

        Parameters
        ----------
        u_past : ndarray, shape (n_input_history,)
            Applied inputs, most recent last.

        Returns
        -------
        ndarray, shape (n_input_history,)
        """
        return u_past + self._offsets

    def predict(self, y_past, u_past, u, context=None):
        """Run the model one sample on the applied input `u` plus ``d_u``.

        Parameters
        ----------
        y_past : ndarray, shape (n_output_lags,)
            Measured outputs (unused).
        u_past : ndarray, shape (n_input_history,)
            Applied inputs before `u`, most recent last.
        u : float
            The input applied over the coming sample.
        context : HorizonContext, optional
            As :meth:`NoBias.predict`.
        """
        # u reaches the output after the model's input delay: the sensitivity is that of
        # the first output it moves, the input held until then
        delay = getattr(self.model, "input_delay", 0) or 0
        yhat, dy = _held_input_prediction(self, context, y_past, u_past,
                                          u + self.input_offset, delay + 1)
        self.y_next = float(yhat[0])
        self.sensitivity = float(dy[delay, 0])
        push(self.y_model, self.y_next)
        push(self._offsets, self.input_offset)
        self.input_offset *= self.retention


def bias_estimator(mode, model, n_output_lags, gains=(0.0, 1.0), n_input_history=None,
                   retention=1.0):
    """The output-bias estimator of the NNMPC's ``bias_correction`` `mode`.

    Parameters
    ----------
    mode : {'none', 'one-step', 'parallel', 'kalman', 'input-kalman'}
        The correction.
    model : NARXModel or compatible
        The prediction model.
    n_output_lags : int
        Length of the model's output history.
    gains : tuple of float, default=(0.0, 1.0)
        ``(state_gain, disturbance_gain)`` of ``'kalman'`` (:func:`random_walk_gains`), or
        ``(state_gain, drift_gain, disturbance_gain)`` of ``'input-kalman'``
        (:func:`trend_gains`).
    n_input_history : int, optional
        Length of the model's input history (``'input-kalman'`` only, required there).
    retention : float, default=1.0
        Share of the input disturbance kept per sample (``'input-kalman'`` only).

    Returns
    -------
    NoBias, OneStepBias, ParallelModelBias, ModelKalmanFilter or InputDisturbanceFilter

    Raises
    ------
    ValueError
        If `mode` is not one of :data:`~cstrctl._constants.BIAS_CORRECTIONS`.
    """
    if mode not in BIAS_CORRECTIONS:
        raise ValueError(f"`bias_correction` must be one of {BIAS_CORRECTIONS}; got "
                         f"{mode!r}.")
    if mode == "none":
        return NoBias()
    if mode == "one-step":
        return OneStepBias(model)
    if mode == "parallel":
        return ParallelModelBias(model, n_output_lags)
    if mode == "input-kalman":
        if n_input_history is None:
            raise ValueError("`n_input_history` is required by 'input-kalman'; got None.")
        return InputDisturbanceFilter(model, n_output_lags, n_input_history, *gains,
                                      retention=retention)
    return ModelKalmanFilter(model, n_output_lags, *gains)
