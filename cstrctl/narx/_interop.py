"""A fitted NARX model as a python-control system: :func:`to_iosystem`, :func:`iosystem_state`.

The model ``yhat(k) = f(y(k-1), ..., y(k-na), u(k-1-nk), ..., u(k-nk-nb), block means)``
is a discrete-time state-space system whose state is its lag window: the last ``na``
outputs and the last ``n_input_history_`` inputs. :func:`to_iosystem` builds it as a
``control.NonlinearIOSystem`` (free run: the system feeds its own outputs back, as
:meth:`NARXModel.simulate` does), so it can be connected to controllers and other
systems with ``control.interconnect``.
"""

from __future__ import annotations

import numpy as np

from cstrctl._validate import as_float_array
from cstrctl.narx._embedding import block_matrix, tank_features

__all__ = ["iosystem_state", "state_names", "to_iosystem"]


def state_names(model):
    """Names of the state of :func:`to_iosystem`, in order.

    Parameters
    ----------
    model : NARXModel
        A fitted model.

    Returns
    -------
    list of str
        ``y_lag1, ..., y_lag{na}``, then ``u_lag1, ..., u_lag{n_input_history_}``:
        ``y_lag i`` is ``y(k-i)``, ``u_lag j`` is ``u(k-j)`` at time ``k``.
    """
    na, H = model.n_output_lags, model.n_input_history_
    return [f"y_lag{i}" for i in range(1, na + 1)] + \
        [f"u_lag{j}" for j in range(1, H + 1)]


def iosystem_state(model, y_past, u_past):
    """The state of :func:`to_iosystem` at time ``k`` from the outputs and inputs before it.

    Parameters
    ----------
    model : NARXModel
        A fitted model.
    y_past : array_like, shape (>= n_output_lags,)
        Outputs up to ``y(k-1)``, most recent last (only the last ``n_output_lags`` are
        read).
    u_past : array_like, shape (>= ``n_input_history_``,)
        Inputs up to ``u(k-1)``, most recent last (only the last ``n_input_history_``
        are read).

    Returns
    -------
    ndarray, shape (n_output_lags + n_input_history_,)
        ``[y(k-1), ..., y(k-na), u(k-1), ..., u(k-n_input_history_)]``.

    Raises
    ------
    ValueError
        If a record is too short or not finite.
    """
    na, H = model.n_output_lags, model.n_input_history_
    y_past = as_float_array("y_past", np.ravel(y_past), shape=(None,))
    u_past = as_float_array("u_past", np.ravel(u_past), shape=(None,))
    if y_past.size < na:
        raise ValueError(f"`y_past` must hold at least n_output_lags = {na} outputs; "
                         f"got {y_past.size}.")
    if u_past.size < H:
        raise ValueError(f"`u_past` must hold at least n_input_history_ = {H} inputs; "
                         f"got {u_past.size}.")
    return np.concatenate([y_past[::-1][:na], u_past[::-1][:H]])


def to_iosystem(model, name=None):
    """The model as a discrete-time ``control.NonlinearIOSystem`` (free run).

    Parameters
    ----------
    model : NARXModel
        A fitted model.
    name : str, optional
        Name of the system (python-control's default ``sys[i]`` when omitted).

    Returns
    -------
    control.NonlinearIOSystem
        Sample time ``dt = model.dt_``, one input ``u``, one output ``yhat``, and
        ``n_output_lags + n_input_history_`` states (:func:`state_names`).

    Notes
    -----
    State at time ``k`` (``na = n_output_lags``, ``H = n_input_history_ = nb + nk +`` the
    lengths of the input blocks)::

        x(k) = [y(k-1), ..., y(k-na), u(k-1), ..., u(k-H)]

    the model's lag window. The output is the model's prediction from it, with no
    direct feedthrough of ``u(k)``, so the system can close a loop::

        yhat(k) = f(x(k))
        x(k+1)  = [yhat(k), y(k-1), ..., y(k-na+1), u(k), u(k-1), ..., u(k-H+1)]

    where ``f`` forms the regressors ``u(k-1-nk-i)`` (``i < nb``) and, with
    ``input_blocks``, the means of ``u`` over each block from the input part of the
    state (with ``input_tanks``, the tank filters run over their window of it).
    Started with :func:`iosystem_state` from ``y[:m]`` and ``u[:m]`` (``m = max_lag_``)
    and driven by ``u[m:]``, its outputs are
    ``NARXModel.simulate(u, y[:m])[m:]``, the same arithmetic to the last bits (a
    matrix-vector product may be summed in another order than simulate's matrix
    product; ``tests/test_narx_interop.py`` checks 1e-12 relative).
    """
    import control  # python-control is heavy to import: only when converting

    net = model._fitted_net()
    A, a, v, c, lin = net.unscaled_weights()
    na, nb, nk = model.n_output_lags, model.n_input_lags, model.input_delay
    blocks = model._blocks()
    H = model.n_input_history_
    T = block_matrix(nb, blocks, model._filters())  # raw lags u(k-1-nk-l) -> regressors
    n_raw = T.shape[0]
    tanks = model._tanks()
    Ay, Au, ly, lu = A[:na], A[na:], lin[:na], lin[na:]
    tanh = net.activation == "tanh"

    def predict(x):
        ylags = x[:na]
        U = x[na + nk:na + nk + n_raw] @ T
        if tanks:
            # the tank filters over their window, oldest input first (as tank_features)
            window = np.append(x[na + nk:na + nk + tanks[1]][::-1], 0.0)
            U = np.concatenate([U, tank_features(window, tanks)[-1]])
        # the same products in the same order as NARXModel.simulate
        z = ylags @ Ay + (U @ Au + a)
        hid = np.tanh(z) if tanh else 0.5 * (1.0 + np.tanh(0.5 * z))
        return (U @ lu + c) + ylags @ ly + hid @ v

    def updfcn(t, x, u, params):
        x = np.asarray(x, dtype=float)
        new = np.empty_like(x)
        new[0] = predict(x)
        new[1:na] = x[:na - 1]
        new[na] = np.ravel(u)[0]
        new[na + 1:] = x[na:na + H - 1]
        return new

    def outfcn(t, x, u, params):
        return np.array([predict(np.asarray(x, dtype=float))])

    kwargs = {} if name is None else {"name": str(name)}
    return control.nlsys(updfcn, outfcn, inputs=["u"], outputs=["yhat"],
                         states=state_names(model), dt=float(model.dt_), **kwargs)
