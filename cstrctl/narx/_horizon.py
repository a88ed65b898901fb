"""The controller's horizon prediction of :class:`cstrctl.narx.NARXModel`: recursive
predictions over ``N`` planned inputs and their analytic Jacobian (forward recursion
through the predictions; block means and input filters folded into the input weights;
tank filters run from the raw window, their sensitivities through their own recursion).

An optimiser evaluates many plans from the same past, so the work is split in two:

- :func:`prepare_horizon` (:meth:`NARXModel.prepare_horizon`), once per controller
  step: checks the histories and computes what the past alone decides, the past inputs'
  part of every hidden pre-activation and of the linear term over the horizon (with
  block means' 1002 raw input lags, most of the cost of a prediction; computed once
  where no row reads a past input, as with the tank model's one lag), and the tank
  filters' contents after the past inputs, carried from the last call when the history
  moved on by one sample (:class:`TankWindows`);
- :meth:`HorizonContext.predict`, once per plan: adds the planned inputs' part (at most
  ``N - input_delay`` lags of each row) and runs the recursion and its Jacobian, compiled
  by numba where it is installed (:mod:`cstrctl.narx._kernel`), in numpy otherwise.

:func:`predict_horizon` (:meth:`NARXModel.predict_horizon`) is the two in one call. The
unscaled weights and the horizon's index maps are kept in the model (its
``_horizon_cache``, rebuilt when the fitted regressor changes).
"""

from __future__ import annotations

import numpy as np

from cstrctl.narx._embedding import _raw_span, block_matrix, tank_coefficients, tank_step
from cstrctl.narx._kernel import horizon_kernel, tank_advance_kernel, tank_windows_kernel

__all__ = ["TANK_WINDOWS_AHEAD", "HorizonContext", "TankWindows", "predict_horizon",
           "prepare_horizon"]


def predict_horizon(model, y_past, u_past, u_future):
    """Predictions ``y(k+1..k+N)`` and ``d yhat / d u_future`` (see the method).

    Parameters
    ----------
    model : NARXModel
        A fitted model.
    y_past, u_past, u_future : array_like
        As :meth:`cstrctl.narx.NARXModel.predict_horizon`.

    Returns
    -------
    yhat : ndarray, shape (N,)
        Predictions ``y(k+1), ..., y(k+N)``.
    dyhat_du : ndarray, shape (N, N)
        ``d yhat[i] / d u_future[j]``.
    """
    u_future = np.asarray(u_future, dtype=float).ravel()
    return prepare_horizon(model, y_past, u_past, u_future.size).predict(u_future)


def prepare_horizon(model, y_past, u_past, n_future):
    """The per-step part of :func:`predict_horizon`: what the past decides (see the method).

    Parameters
    ----------
    model : NARXModel
        A fitted model.
    y_past, u_past : array_like
        As :meth:`cstrctl.narx.NARXModel.predict_horizon`; copied (the caller may
        update its histories in place afterwards).
    n_future : int
        Horizon ``N``: the number of planned inputs of every later prediction.

    Returns
    -------
    HorizonContext
    """
    cache = model.__dict__.get("_horizon_cache")
    if cache is None or cache["regressor"] is not model.regressor_:
        cache = _build_cache(model)
    na, nb, nk = cache["na"], cache["nb"], cache["nk"]
    y_past = np.asarray(y_past, dtype=float).ravel()
    u_past = np.asarray(u_past, dtype=float).ravel()
    if y_past.size < na:
        raise ValueError(f"`y_past` must have at least n_output_lags = {na} entries; "
                         f"got {y_past.size}.")
    p = nb + nk  # nb: raw input lags of the linear features (dense lags, blocks, filters)
    if u_past.size < cache["history"]:
        raise ValueError(f"`u_past` must have at least n_input_history_ = "
                         f"{cache['history']} entries; got {u_past.size}.")
    N = int(n_future)
    if N < 1:
        raise ValueError(f"`u_future` must have at least one entry; got {N}.")
    L = cache["tank_length"]
    if L and N > nk + L - 1:
        raise ValueError(f"the horizon N must be at most input_delay + tank_length - 1 = "
                         f"{nk + L - 1} (each row's oldest tank input must be a past one); "
                         f"got {N}.")
    maps = cache["maps"].get(N)
    if maps is None:  # the constant part first: a thread that finds the maps finds it
        maps = _index_maps(nb, nk, N)
        cache["constant_past"][N] = _constant_past(cache, maps[0], p)
        cache["maps"][N] = maps
    constant = cache["constant_past"][N]
    if constant is None:
        Z_past, C_past = _past_part(cache, maps[0], u_past[-p:], p)
    else:  # no raw lag reads a past input (the tank model's one lag)
        Z_past, C_past = constant[0].copy(), constant[1].copy()
    S_tank = _tank_rows(cache, u_past, N)
    return HorizonContext(cache, maps, y_past[-na:].copy(), Z_past, C_past, S_tank)


def _past_part(cache, past_idx, u_last, p):
    """The past inputs' part of each row's hidden pre-activations and linear term."""
    # row i holds the raw lags u(k+i-nk-l), l = 0..nb-1; a planned input reads the zero
    # appended after the past ones, so this is the past inputs' part alone
    u_ext = np.empty(p + 1)
    u_ext[:p] = u_last
    u_ext[p] = 0.0
    # one product for both parts: [Au | lu] (the hidden and the linear weights)
    past = u_ext[past_idx] @ cache["Aul"]
    return past[:, :-1] + cache["a"], past[:, -1] + cache["c"]


def _constant_past(cache, past_idx, p):
    """:func:`_past_part` when no row reads a past input (every index is the zero at
    ``p``), the same for every history, so computed once (the same arithmetic, the same
    bits); else None."""
    if np.any(past_idx != p):
        return None
    return _past_part(cache, past_idx, np.zeros(p), p)


def _tank_rows(cache, u_past, N):
    """Tank contents of each row after its past inputs, ``(N, n_tanks)``."""
    windows = cache["tank_windows"]
    if windows is None:
        return np.zeros((N, 0))
    return windows.rows(np.ascontiguousarray(u_past[-(cache["nk"] + windows.length):]), N)


#: Windows computed ahead when a controller's next step needs a window its carried
#: tank contents lack: one pass over the window's ``tank_length`` inputs serves that many
#: later steps (:class:`TankWindows`).
TANK_WINDOWS_AHEAD = 256


class TankWindows:
    """The horizon rows' tank contents after their past inputs, carried between calls.

    Row ``i`` of a horizon reads the window of the ``tank_length`` raw inputs that ends
    at its newest lag, restarted at the steady state of the window's oldest input (the
    feature's definition, :func:`cstrctl.narx._embedding.tank_features`); with ``p =
    input_delay + tank_length`` past inputs ``u_ext``, its past part is the window that
    starts at ``u_ext[1 + i]`` run up to the newest past input. Computed from scratch
    that is ``N`` runs of ``tank_length`` square roots per call. A controller's next
    call reads the same inputs shifted by one sample: window ``1 + i`` then is the
    previous call's window ``2 + i`` with the new input added (the same arithmetic, so
    the same bits), and only windows never computed before must run from scratch, a
    block of :data:`TANK_WINDOWS_AHEAD` at a time in one pass over their inputs.

    The carried state is the last call's inputs and contents: a call with the same
    inputs or the same shifted by one sample reuses them, any other starts afresh; so
    the contents never depend on the calls' history, only their cost does. One state
    per model; a call reads and replaces it whole, so concurrent callers get correct
    contents.

    Parameters
    ----------
    input_delay, tank_length : int
        ``nk`` and ``L`` of the model.
    tb, tc : ndarray, shape (n_tanks,)
        :func:`cstrctl.narx._embedding.tank_coefficients`.
    """

    __slots__ = ("_state", "length", "nk", "tb", "tc")

    def __init__(self, input_delay, tank_length, tb, tc):
        self.nk, self.length = int(input_delay), int(tank_length)
        self.tb, self.tc = tb, tc
        self._state = None

    def rows(self, u_ext, N):
        """Each row's tank contents after its past inputs.

        Parameters
        ----------
        u_ext : ndarray, shape (input_delay + tank_length,)
            The past inputs, most recent last (read, not kept).
        N : int
            Rows of the horizon, at most ``input_delay + tank_length - 1``.

        Returns
        -------
        ndarray, shape (N, n_tanks)
            Row ``i``: the contents of the window that starts at ``u_ext[1 + i]``.
        """
        state = self._state  # read once: another caller may replace it meanwhile
        known, fresh = None, True
        new = u_ext.tobytes()  # compared bit for bit: bytes compare in one memcmp
        if state is not None:
            key, contents = state
            if new == key:
                known, fresh = contents, False
            # the last call's inputs after its oldest one (a view: no copy of 24 kB)
            elif new.startswith(memoryview(key)[u_ext.itemsize:]):
                known, fresh = self._advance(contents, u_ext[-1]), False
        if known is None:
            known = np.zeros((0, self.tb.size))
        n = known.shape[0]
        if n < N:
            # a fresh history computes its own rows; a history that moves on computes the
            # windows of the coming steps with them
            stop = 1 + N if fresh else min(u_ext.size, 1 + N + TANK_WINDOWS_AHEAD)
            known = np.concatenate([known, _tank_windows(u_ext, 1 + n, stop, self.length,
                                                         self.tb, self.tc)])
        self._state = (new, known)
        return known[:N]

    def _advance(self, contents, u_new):
        """The contents of the windows one sample later: window ``j`` is the last call's
        ``j + 1`` with `u_new` added, unless that window held its ``tank_length`` inputs
        already (``j < input_delay``: it ended before the newest past input); compiled
        when numba is installed (:func:`cstrctl.narx._kernel._tank_advance`)."""
        first_open = max(self.nk - 1, 0)  # row r holds window j = r + 1
        kernel = tank_advance_kernel()
        if kernel is not None:
            return kernel(contents, float(u_new), first_open, self.tb, self.tc)
        moved = contents[1:].copy()
        moved[first_open:] = tank_step(moved[first_open:], u_new, self.tb, self.tc)
        return moved


def _tank_windows(u_ext, a, b, L, tb, tc):
    """The windows ``a <= j < b`` of :func:`cstrctl.narx._kernel._tank_windows`: compiled
    when numba is installed, else the same arithmetic over slices of windows in numpy
    (one vectorised step per input, not per window)."""
    kernel = tank_windows_kernel()
    if kernel is not None:
        return kernel(u_ext, a, b, L, tb, tc)
    Z = ((u_ext[a:b, None] + tc) / tb) ** 2
    for idx in range(a, u_ext.size):
        open_ = slice(max(a, idx - L + 1) - a, min(b, idx + 1) - a)
        Z[open_] = tank_step(Z[open_], u_ext[idx], tb, tc)
    return Z


class HorizonContext:
    """The past of one controller step, reused by every prediction of the step's plans.

    Made by :func:`prepare_horizon` (:meth:`NARXModel.prepare_horizon`); holds copies of
    the caller's histories, so they may change afterwards (the tank state ``S_tank`` is a
    view of the windows :class:`TankWindows` carries to the next step: never written).

    Parameters
    ----------
    cache : dict
        The model's unscaled weights split by lag kind (``_horizon_cache``).
    maps : tuple of ndarray
        Index maps of the horizon (:func:`_index_maps`).
    y_start : ndarray, shape (n_output_lags,)
        The outputs the recursion starts from, most recent last.
    Z_past : ndarray, shape (N, n_hidden)
        The past inputs' part of the hidden pre-activations (biases included).
    C_past : ndarray, shape (N,)
        The past inputs' part of the linear term (output offset included).
    S_tank : ndarray, shape (N, n_tanks)
        The tank filters' contents of each row after its past inputs (no columns
        without ``input_tanks``).

    Attributes
    ----------
    n_future : int
        Horizon ``N`` of the predictions.
    """

    __slots__ = ("C_past", "S_tank", "Z_past", "_cache", "_maps", "n_future", "y_start")

    def __init__(self, cache, maps, y_start, Z_past, C_past, S_tank):
        self._cache = cache
        self._maps = maps
        self.y_start = y_start
        self.Z_past = Z_past
        self.C_past = C_past
        self.S_tank = S_tank
        self.n_future = Z_past.shape[0]

    def predict(self, u_future):
        """Predictions ``y(k+1..k+N)`` for planned inputs and their Jacobian.

        Parameters
        ----------
        u_future : array_like, shape (N,)
            Planned inputs ``u(k), ..., u(k+N-1)``.

        Returns
        -------
        yhat : ndarray, shape (N,)
            Predictions ``y(k+1), ..., y(k+N)``.
        dyhat_du : ndarray, shape (N, N)
            ``d yhat[i] / d u_future[j]``, zero for ``j > i - input_delay``.

        Raises
        ------
        ValueError
            If `u_future` does not hold ``N`` entries.
        """
        u_future = np.asarray(u_future, dtype=float).ravel()
        N = self.n_future
        if u_future.size != N:
            raise ValueError(f"`u_future` must have N = {N} entries (the prepared "
                             f"horizon); got {u_future.size}.")
        kernel = horizon_kernel()
        if kernel is not None:
            y_start, Z_past, C_past, *weights = self.kernel_arguments()
            return kernel(y_start, Z_past, C_past, u_future, *weights)
        return self._predict_numpy(u_future)

    def kernel_arguments(self):
        """The arguments of the compiled recursion besides the planned inputs.

        For kernels that inline the recursion (:mod:`cstrctl.narx._kernel`), such as the
        NNMPC's compiled optimiser.

        Returns
        -------
        tuple
            ``(y_start, Z_past, C_past, Ay, Au, ly, lu, v, input_delay, K, logistic,
            S_tank, tb, tc, At, lt)``: the start, the past's part, the weights on the
            output lags and the raw input lags (hidden, then linear), the output
            weights, the delay, the number of input lags a planned input can reach,
            whether the activation is logistic, and the tank filters: each row's
            contents after its past inputs, their coefficients ``b``, ``c``
            (:func:`cstrctl.narx._embedding.tank_coefficients`) and the weights on
            their outflows (hidden, then linear; empty without ``input_tanks``).
        """
        c = self._cache
        return (self.y_start, self.Z_past, self.C_past, c["Ay"], c["Au"], c["ly"], c["lu"],
                c["v"], c["nk"], self._maps[1].shape[1], c["logistic"], self.S_tank,
                c["tb"], c["tc"], c["At"], c["lt"])

    def _predict_numpy(self, u_future):
        """:meth:`predict` in numpy (without numba; the reference of the compiled kernel)."""
        c = self._cache
        N = self.n_future
        _, fut_idx, jac_idx = self._maps
        Ay, Au, ly, lu, v = c["Ay"], c["Au"], c["ly"], c["lu"], c["v"]
        na, K = c["na"], fut_idx.shape[1]
        # the planned inputs' lags (index 0 of uf_ext is a zero: no planned input there)
        uf_ext = np.empty(N + 1)
        uf_ext[0] = 0.0
        uf_ext[1:] = u_future
        U_fut = uf_ext[fut_idx]
        Q, dQ = self._tanks_numpy(u_future)
        Zu = self.Z_past + U_fut @ Au[:K] + Q @ c["At"]
        Cu = self.C_past + U_fut @ lu[:K] + Q @ c["lt"]
        ybuf = np.empty(na + N)  # y(k+1+i) = ybuf[na + i]
        ybuf[:na] = self.y_start
        H = np.empty((N, v.size))
        logistic = c["logistic"]
        for i in range(N):
            ylags = ybuf[i:na + i][::-1]
            z = ylags @ Ay + Zu[i]
            hid = 0.5 * (1.0 + np.tanh(0.5 * z)) if logistic else np.tanh(z)
            H[i] = hid
            ybuf[na + i] = Cu[i] + ylags @ ly + hid @ v
        dH = H * (1.0 - H) if logistic else 1.0 - H * H
        Vd = dH * v
        Gy = Vd @ Ay.T + ly  # (N, na): d f_i / d y-lags
        # only lags l <= i - nk < N - nk can hold a planned input; the others (most of a
        # long block memory) read past inputs only and do not enter the Jacobian
        Gu = np.zeros((N, K + 1))  # (N, K) d f_i / d u-lags, and a zero column
        Gu[:, 1:] = Vd @ Au[:K].T + lu[:K]
        B = Gu[np.arange(N)[:, None], jac_idx]  # B[i, j] = d f_i / d u_future[j], direct
        # through the tank outflows: (d f_i / d q_i) @ (d q_i / d u_future)
        B += np.einsum("it,itj->ij", Vd @ c["At"].T + c["lt"], dQ)
        D = np.zeros((na + N, N))  # d ybuf / d u_future
        for i in range(N):
            D[na + i] = Gy[i] @ D[i:na + i][::-1] + B[i]
        return ybuf[na:].copy(), D[na:].copy()

    def _tanks_numpy(self, u_future):
        """Each row's tank outflows ``(N, n_tanks)`` and their derivatives ``(N, n_tanks,
        N)`` w.r.t. the planned inputs (the recursion of :mod:`cstrctl.narx._kernel`).

        The rows advance together: planned input ``j`` enters rows ``i >= j +
        input_delay``, one vectorised step over them (``N - input_delay`` steps in all,
        not one per row and input); elementwise, so each row's numbers are those of its
        own loop."""
        c = self._cache
        tb, tc, nk = c["tb"], c["tc"], c["nk"]
        N, nt = self.n_future, tb.size
        z = self.S_tank.copy()
        dQ = np.zeros((N, nt, N))  # d z / d u_future, then d q / d u_future
        for j in range(N - nk):
            rows = slice(j + nk, N)
            zr = z[rows]
            pos = zr > 0.0
            g = np.where(pos, 1.0 - tb / (2.0 * np.sqrt(np.where(pos, zr, 1.0))), 1.0)
            dQ[rows, :, :j] *= g[:, :, None]
            dQ[rows, :, j] = 1.0
            z[rows] = tank_step(zr, u_future[j], tb, tc)
        r = np.sqrt(np.maximum(z, 0.0))
        pos = z > 0.0
        dQ *= np.where(pos, tb / (2.0 * np.where(pos, r, 1.0)), 0.0)[:, :, None]
        return tb * r - tc, dQ


def _index_maps(nb, nk, N):
    """Gather maps of a horizon of ``N`` samples (``K = min(nb, N - nk)`` planned lags).

    ``past_idx`` (N, nb): row i, raw lag l reads ``u_ext[p - nk + i - l]`` of the past
    inputs (``p = nb + nk`` of them), or ``p`` (a zero) where it holds a planned input.
    ``fut_idx`` (N, K): ``1 + j`` where lag l of row i holds ``u_future[j]``
    (``j = i - nk - l >= 0``), else 0 (a zero). ``jac_idx`` (N, N): ``1 + l`` where
    ``u_future[j]`` is lag ``l = i - nk - j < K`` of row i, else 0 (a zero).
    """
    p = nb + nk
    K = max(0, min(nb, N - nk))
    rows = np.arange(N)[:, None]
    past_idx = (p - nk) + rows - np.arange(nb)
    past_idx[past_idx >= p] = p
    j = rows - nk - np.arange(K)
    fut_idx = np.where(j >= 0, 1 + j, 0)
    lag = rows - nk - np.arange(N)
    jac_idx = np.where((lag >= 0) & (lag < K), 1 + lag, 0)
    return past_idx, fut_idx, jac_idx


def _build_cache(model):
    """Unscaled weights split by lag kind, kept in the model for :func:`prepare_horizon`."""
    net = model._fitted_net()
    na, nb, nk = model.n_output_lags, model.n_input_lags, model.input_delay
    A, a, v, c, lin = net.unscaled_weights()
    blocks, filters, tanks = model._blocks(), model._filters(), model._tanks()
    # weights on the raw input lags u(t-1-nk-l): block means and filters folded in
    T = block_matrix(nb, blocks, filters)
    n_lin = na + T.shape[1]  # the tank outflows are the last columns
    Au, lu = T @ A[na:n_lin], T @ lin[na:n_lin]
    tb, tc = tank_coefficients(tanks) if tanks else (np.zeros(0), np.zeros(0))
    cache = {"regressor": model.regressor_, "na": na, "nb": T.shape[0], "nk": nk,
             "Ay": A[:na].copy(), "Au": Au, "a": a, "v": v, "c": c, "ly": lin[:na].copy(),
             "lu": lu, "Aul": np.column_stack([Au, lu]),
             "logistic": net.activation == "logistic",
             "history": nk + _raw_span(nb, blocks, filters, tanks),
             "tank_length": tanks[1] if tanks else 0, "tb": tb, "tc": tc,
             "tank_windows": TankWindows(nk, tanks[1], tb, tc) if tanks else None,
             "At": np.ascontiguousarray(A[n_lin:]), "lt": lin[n_lin:].copy(),
             "maps": {}, "constant_past": {}}
    model.__dict__["_horizon_cache"] = cache
    return cache
