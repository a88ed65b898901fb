"""Neural NARX identification: lag embedding, an MLP refined by Levenberg-Marquardt,
one-step / k-step / free-run prediction and the derivatives a predictive controller needs.

Lag convention (fixed, shared with :mod:`cstrctl.validation` and the controllers)::

    y(t+1) = f(y(t), ..., y(t-na+1), u(t-nk), ..., u(t-nk-nb+1))

with ``na = n_output_lags``, ``nb = n_input_lags``, ``nk = input_delay`` (the paper:
2, 2, 0). Data convention: ``y[k] = Cb(k dt)`` and ``u[k]`` is held over
``[k dt, (k+1) dt)``, so ``y[k+1]`` depends on ``u[k]``.

Two layers:

- :class:`NARXRegressor`, a scikit-learn regressor on a plain regressor matrix: a
  one-hidden-layer network, first fitted by :class:`sklearn.neural_network.MLPRegressor`
  (L-BFGS), then refined from the same weights by Levenberg-Marquardt
  (:func:`scipy.optimize.least_squares`, ``method='lm'``, analytic Jacobian).
- :class:`NARXModel`, the time-series layer: lag embedding of ``(u, y)`` records, a model
  sample time that is a multiple of the data's, training on one-step, k-step or free-run
  (simulation) error, predictions, the controller's :meth:`NARXModel.predict_horizon`,
  safe save/load and the conversion to a discrete-time ``control.NonlinearIOSystem``
  (:meth:`NARXModel.to_iosystem`).

Presets (:mod:`cstrctl.narx.presets`): :func:`fit_paper_model` (the paper's 4-7-1,
one-step LM at 0.2 s), :func:`fit_best_model` (:data:`BEST_PARAMS` on :data:`BEST_DATA`)
and :func:`fit_control_model` (the NNMPC's model). The structure sweep is
:mod:`cstrctl.narx.sweep`.

Files, one part each:

- ``_embedding.py``: :func:`lag_embed`, the lag, block and record checks, input blocks.
- ``_net.py``: the network's forward pass and analytic Jacobians (vectorised numpy).
- ``_lm.py``: the Levenberg-Marquardt driver (MINPACK or normal equations).
- ``_rollout.py``: batched recursive prediction with forward sensitivities.
- ``_regressor.py``: :class:`NARXRegressor`.
- ``_model.py``: :class:`NARXModel` (parameters, fit, predictions, scores).
- ``_training.py``: the multi-step (k-step, free-run) LM stage of :meth:`NARXModel.fit`.
- ``_horizon.py``: :meth:`NARXModel.prepare_horizon` (once per controller step) and
  :meth:`NARXModel.predict_horizon`, with their cached weights.
- ``_kernel.py``: the per-plan recursion of the horizon prediction as plain loops, compiled
  by numba when it is installed.
- ``_io.py``: the model file format (:meth:`NARXModel.save`, :meth:`NARXModel.load`).
- ``_interop.py``: the model as a python-control system (:meth:`NARXModel.to_iosystem`).
- ``presets.py``, ``sweep.py``: the models of a run and the structure sweep.

Record operations (:func:`cstrctl.data.decimate_io`,
:func:`cstrctl.data.concatenate_records`) live in :mod:`cstrctl.data`.
"""

from cstrctl.narx._embedding import lag_embed
from cstrctl.narx._horizon import HorizonContext
from cstrctl.narx._io import FORMAT_VERSION
from cstrctl.narx._model import NARXModel, nrmse
from cstrctl.narx._regressor import NARXRegressor
from cstrctl.narx.presets import (
    BEST_DATA,
    BEST_PARAMS,
    BLOCK_PARAMS,
    CONTROL_DATA,
    CONTROL_PARAMS,
    FILTER_PARAMS,
    FOCUS_PARAMS,
    PAPER_PARAMS,
    TANK_PARAMS,
    fit_best_model,
    fit_control_model,
    fit_paper_model,
)
from cstrctl.narx.sweep import SweepResult, hidden_size_sweep

__all__ = [
    "BEST_DATA",
    "BEST_PARAMS",
    "BLOCK_PARAMS",
    "CONTROL_DATA",
    "CONTROL_PARAMS",
    "FILTER_PARAMS",
    "FOCUS_PARAMS",
    "FORMAT_VERSION",
    "PAPER_PARAMS",
    "TANK_PARAMS",
    "HorizonContext",
    "NARXModel",
    "NARXRegressor",
    "SweepResult",
    "fit_best_model",
    "fit_control_model",
    "fit_paper_model",
    "hidden_size_sweep",
    "lag_embed",
    "nrmse",
]
