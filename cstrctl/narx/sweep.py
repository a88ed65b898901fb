"""The structure sweep: NARX models over hidden sizes and lag orders, scored on a
validation record (:func:`hidden_size_sweep`, :class:`SweepResult`).

:meth:`SweepResult.plot` draws through :func:`cstrctl.plotting.identification.sweep_plot`.
"""

from __future__ import annotations

import json
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from sklearn.exceptions import ConvergenceWarning  # light: sklearn.base loaded it already
from tqdm.auto import tqdm

from cstrctl._constants import SWEEP_CRITERIA
from cstrctl._validate import check_int
from cstrctl.data import atomic_write, decimate_io
from cstrctl.narx._embedding import MAX_LAG
from cstrctl.narx._model import NARXModel
from cstrctl.narx._regressor import MAX_HIDDEN_UNITS
from cstrctl.plotting.identification import sweep_plot

__all__ = ["SweepResult", "hidden_size_sweep"]


@dataclass(frozen=True)
class SweepResult:
    """Validation errors of NARX models over hidden sizes and lag orders.

    Parameters
    ----------
    rows : tuple of dict
        One per fitted model: ``n_output_lags``, ``n_input_lags``, ``hidden_layer_size``,
        ``n_params``, ``fit_time`` (s), ``train_one_step``, ``val_one_step``,
        ``val_k_step``, ``val_free_run`` (NRMSE) and ``k``.
    criterion : str
        The column minimised by :attr:`best`.
    model_params : dict
        The other :class:`NARXModel` parameters used for every fit.
    """

    rows: tuple
    criterion: str = "val_one_step"
    model_params: dict = field(default_factory=dict)

    @property
    def best(self):
        """The row with the smallest ``criterion``."""
        return min(self.rows, key=lambda r: r[self.criterion])

    def table(self):
        """The rows as a dict of numpy columns.

        Returns
        -------
        dict of str to ndarray
            One array per row key, in the order of :attr:`rows`.
        """
        return {key: np.array([r[key] for r in self.rows]) for key in self.rows[0]}

    def summary(self):
        """A fixed-width text table, best row marked with ``*``.

        Returns
        -------
        str
            One line per row, then the best structure.
        """
        cols = ("n_output_lags", "n_input_lags", "hidden_layer_size", "n_params",
                "train_one_step", "val_one_step", "val_k_step", "val_free_run", "fit_time")
        heads = ("na", "nb", "hidden", "params", "train 1-step", "val 1-step",
                 f"val {self.rows[0]['k']}-step", "val free run", "fit (s)")
        lines = ["  " + " ".join(f"{h:>12}" for h in heads)]
        best = self.best
        for r in self.rows:
            cells = [f"{r[c]:>12d}" if isinstance(r[c], int) else f"{r[c]:>12.4g}"
                     for c in cols]
            lines.append(("* " if r is best else "  ") + " ".join(cells))
        lines.append(f"best by {self.criterion}: na={best['n_output_lags']}, "
                     f"nb={best['n_input_lags']}, hidden={best['hidden_layer_size']}")
        return "\n".join(lines)

    def plot(self, ax=None):
        """Validation NRMSE against hidden size, one line per lag order and error kind.

        Drawn by :func:`cstrctl.plotting.identification.sweep_plot`.

        Parameters
        ----------
        ax : matplotlib.axes.Axes, optional
            Axes to draw on; a new figure when omitted.

        Returns
        -------
        matplotlib.axes.Axes
        """
        return sweep_plot(self, ax=ax)

    def to_dict(self):
        """JSON-serialisable form.

        Returns
        -------
        dict
            ``rows`` (a list), ``criterion`` and ``model_params``.
        """
        return {"rows": list(self.rows), "criterion": self.criterion,
                "model_params": self.model_params}

    def save(self, path):
        """Write as JSON.

        Parameters
        ----------
        path : str or os.PathLike
            Target file.
        """
        with atomic_write(path, "w") as fh:
            json.dump(self.to_dict(), fh, indent=1)

    @classmethod
    def load(cls, path):
        """Read a JSON file written by :meth:`save`.

        Parameters
        ----------
        path : str or os.PathLike
            A file written by :meth:`save`.

        Returns
        -------
        SweepResult
            The sweep, rows as saved.
        """
        with open(path) as fh:
            d = json.load(fh)
        return cls(rows=tuple(d["rows"]), criterion=d["criterion"],
                   model_params=d["model_params"])


def hidden_size_sweep(train, validation, *, hidden_sizes=range(1, 16), lag_orders=((2, 2),),
                      k=7, criterion="val_one_step", random_state=0, progress=False,
                      **model_params):
    """Fit a NARX model for every hidden size and lag order; score on a validation record.

    Parameters
    ----------
    train, validation : IODataset
        Records at the data's sample time (e.g. ``data.split()``).
    hidden_sizes : iterable of int, default=range(1, 16)
        Hidden sizes to fit, each in ``[1, MAX_HIDDEN_UNITS]`` (1000).
    lag_orders : iterable of (int, int), default=((2, 2),)
        ``(n_output_lags, n_input_lags)`` pairs.
    k : int, default=7
        Horizon of the k-step error.
    criterion : {'val_one_step', 'val_k_step', 'val_free_run'}, default='val_one_step'
        Column that selects :attr:`SweepResult.best`.
    random_state : int, default=0
        Seed of every model's initial weights.
    progress : bool, default=False
        Show a tqdm progress bar.
    **model_params
        Other :class:`NARXModel` parameters (loss, sample_time_multiple, ...).

    Returns
    -------
    SweepResult
        One row per fitted model, in the order of ``lag_orders`` then ``hidden_sizes``.

    Raises
    ------
    ValueError
        If ``criterion`` is unknown, a size or lag is out of range or a list is empty
        (before any fit).
    """
    if criterion not in SWEEP_CRITERIA:
        raise ValueError(f"`criterion` must be one of {SWEEP_CRITERIA}; got {criterion!r}.")
    hidden_sizes = [check_int("hidden_sizes", h, minimum=1, maximum=MAX_HIDDEN_UNITS)
                    for h in hidden_sizes]
    lag_orders = [(check_int("n_output_lags", a, minimum=1, maximum=MAX_LAG),
                   check_int("n_input_lags", b, minimum=1, maximum=MAX_LAG))
                  for a, b in lag_orders]
    if not hidden_sizes or not lag_orders:
        raise ValueError("`hidden_sizes` and `lag_orders` must not be empty.")
    m = model_params.get("sample_time_multiple", 1)
    u_tr, y_tr = decimate_io(train.u, train.y, m)
    u_va, y_va = decimate_io(validation.u, validation.y, m)
    rows = []
    grid = [(a, b, h) for a, b in lag_orders for h in hidden_sizes]
    for na, nb, h in tqdm(grid, disable=not progress, desc="NARX sweep"):
        model = NARXModel(na, nb, hidden_layer_size=h, random_state=random_state,
                          **model_params)
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            model.fit(train)
        fit_time = time.perf_counter() - t0
        sv = model.score_record(u_va, y_va, k=k)
        st = model.score_record(u_tr, y_tr, k=1)
        rows.append({"n_output_lags": na, "n_input_lags": nb, "hidden_layer_size": h,
                     "n_params": int(model.regressor_.n_params_), "fit_time": fit_time,
                     "train_one_step": st["one_step"], "val_one_step": sv["one_step"],
                     "val_k_step": sv["k_step"], "val_free_run": sv["free_run"], "k": k})
    return SweepResult(rows=tuple(rows), criterion=criterion, model_params=dict(model_params))
