"""The NARX model file: :func:`save_model` and :func:`load_model` (format version
:data:`FORMAT_VERSION`).

One ``.npz`` holding the network's arrays (``theta``, ``x_mean``, ``x_scale``) and a JSON
``metadata`` string (the format name and version, the model's parameters and its fitted
scalars); written and read without pickle. :func:`load_model` checks every field against
the parameters and raises a ``ValueError`` naming what is wrong.
"""

from __future__ import annotations

import json
import zipfile

import numpy as np

from cstrctl._validate import check_finite_positive
from cstrctl.data._files import atomic_write
from cstrctl.narx import _net
from cstrctl.narx._embedding import _max_lag, _raw_span

__all__ = ["FORMAT_VERSION", "load_model", "save_model"]

#: Version of the file format written by :meth:`NARXModel.save`.
FORMAT_VERSION = 1
_FORMAT_NAME = "cstrctl.narx.NARXModel"


def save_model(model, path):
    """Write a fitted model to ``path`` (npz with arrays + JSON metadata, no pickle).

    Parameters
    ----------
    model : NARXModel
        A fitted model.
    path : str or os.PathLike
        Target file.
    """
    net = model._fitted_net()
    meta = {
        "format": _FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "params": {k: v for k, v in model.get_params().items()
                   if k != "random_state" or v is None or isinstance(v, int)},
        "dt_": model.dt_,
        "data_dt_": model.data_dt_,
        "max_lag_": model.max_lag_,
        "n_train_samples_": model.n_train_samples_,
        "y_mean_": net.y_mean,
        "y_scale_": net.y_scale,
    }
    # replaced only once written whole: an interrupted save leaves the old file
    with atomic_write(path) as fh:
        np.savez(fh, metadata=np.array(json.dumps(meta)), theta=net.theta,
                 x_mean=net.x_mean, x_scale=net.x_scale)


def load_model(model_class, path):
    """Read a model written by :func:`save_model`.

    Parameters
    ----------
    model_class : type
        :class:`cstrctl.narx.NARXModel` (or a subclass), the class to build.
    path : str or os.PathLike
        A file written by :func:`save_model`.

    Returns
    -------
    NARXModel
        The fitted model, ready to predict.

    Raises
    ------
    ValueError
        If the file is not a cstrctl NARX model file, is corrupt, or has an
        unsupported format version.
    """
    bad = f"`path` is not a cstrctl NARX model file: {path}"
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ValueError(f"{bad} ({exc}).") from exc
    if not isinstance(arrays, dict) or "metadata" not in arrays:
        raise ValueError(f"{bad} (no metadata).")
    try:
        meta = json.loads(str(arrays["metadata"]))
        fmt, version = meta["format"], meta["format_version"]
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"{bad} (unreadable metadata).") from exc
    if fmt != _FORMAT_NAME:
        raise ValueError(f"{bad} (format {fmt!r}).")
    if version != FORMAT_VERSION:
        raise ValueError(f"unsupported NARX model format version {version!r} in {path}; "
                         f"this cstrctl reads version {FORMAT_VERSION}.")
    try:
        model = model_class(**meta["params"])
        if model.input_blocks is not None:
            model.input_blocks = model._blocks()
        if model.input_filters is not None:
            model.input_filters = tuple(model.input_filters)
        if model.input_tanks is not None:
            model.input_tanks = tuple(tuple(pair) for pair in model.input_tanks)
        _, nb, nk = model._check_params()
        n_in, n_h = model._n_inputs(), model.hidden_layer_size
        theta = np.asarray(arrays["theta"], dtype=float)
        x_mean = np.asarray(arrays["x_mean"], dtype=float)
        x_scale = np.asarray(arrays["x_scale"], dtype=float)
        if theta.shape != (_net.n_params(n_in, n_h),) or x_mean.shape != (n_in,) \
                or x_scale.shape != (n_in,):
            raise ValueError("array shapes do not match the parameters")
        if not (np.isfinite(theta).all() and np.isfinite(x_mean).all()
                and np.isfinite(x_scale).all() and (x_scale > 0).all()):
            raise ValueError("`theta`, `x_mean` and `x_scale` must be finite and "
                             "`x_scale` > 0")
        y_mean = float(meta["y_mean_"])
        if not np.isfinite(y_mean):
            raise ValueError(f"`y_mean_` must be finite; got {y_mean}")
        y_scale = check_finite_positive("y_scale_", meta["y_scale_"])
        dt = check_finite_positive("dt_", meta["dt_"])
        data_dt = check_finite_positive("data_dt_", meta["data_dt_"])
        if not np.isclose(dt, data_dt * model.sample_time_multiple, rtol=1e-9, atol=0):
            raise ValueError(f"`dt_` must be sample_time_multiple * data_dt_ = "
                             f"{data_dt * model.sample_time_multiple}; got {dt}")
        max_lag = _max_lag(model.n_output_lags, nb, nk, model._blocks(), model._filters(),
                           model._tanks())
        if meta["max_lag_"] != max_lag:
            raise ValueError(f"`max_lag_` must be {max_lag} for these lags; got "
                             f"{meta['max_lag_']!r}")
        reg = model._make_regressor(early_stopping=False)
        reg._set_weights(theta, n_in)
        reg.x_mean_, reg.x_scale_ = x_mean, x_scale
        reg.y_mean_, reg.y_scale_ = y_mean, y_scale
        reg.n_features_in_ = n_in
        reg.n_params_ = theta.size
        reg.init_n_iter_ = 0
        reg.optimize_result_ = None
        model.regressor_ = reg
        model.dt_ = dt
        model.data_dt_ = data_dt
        model.max_lag_ = max_lag
        model.n_input_history_ = nk + _raw_span(nb, model._blocks(), model._filters(),
                                                model._tanks())
        model.n_train_samples_ = int(meta["n_train_samples_"])
        model.optimize_result_ = None
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{bad} (corrupt content: {exc}).") from exc
    return model
