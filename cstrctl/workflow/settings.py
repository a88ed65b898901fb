"""Settings of a run that have no configuration class of their own in the library.

The NARX models are scikit-learn style estimators configured by keyword parameters, so
:class:`NARXParams` holds one model's keywords (a preset of :mod:`cstrctl.narx` with
changes) and checks them with the model's own checks. The hidden-size sweep, the
validation, the PI tuning and the choice of scenarios are function arguments in the
library; their settings are frozen dataclasses here, checked with the library's own
checks where it has them.
"""

from __future__ import annotations

import numbers
import types
from collections.abc import Mapping
from dataclasses import dataclass, field

from cstrctl._constants import MISMATCH_PARAMETERS, MODEL_PRESETS, SCENARIOS, SWEEP_CRITERIA
from cstrctl._validate import check_finite_positive, check_int, rename_keys
from cstrctl.controllers import PIController
from cstrctl.narx import BEST_PARAMS, CONTROL_PARAMS, PAPER_PARAMS, NARXModel
from cstrctl.scenarios import (
    MISMATCH_SETPOINTS,
    SCENARIO_KEYS,
    Scenario,
    mismatch_label,
    mismatch_scenario,
)
from cstrctl.scenarios._record import _resize

__all__ = ["DEFAULT_MISMATCH", "MISMATCH_RUN_HOLD", "NARX_DEFAULTS", "NOISY_TEST_STREAM",
           "SWEEP_MODEL_PARAMS", "Models", "NARXParams", "PISettings",
           "ScenarioSettings", "SweepSettings", "ValidationSettings"]

#: Every keyword parameter of :class:`cstrctl.narx.NARXModel` and its default.
NARX_DEFAULTS = types.MappingProxyType(NARXModel().get_params())

#: NARXModel parameters of every fit of the hidden-size sweep (besides the lags and the
#: hidden size it varies): the paper's training settings.
SWEEP_MODEL_PARAMS = types.MappingProxyType(
    {"input_delay": 0, "activation": "tanh", "alpha": 1e-4, "init_max_iter": 200,
     "max_nfev": 200})

#: Spawn key of the noise of the noisy test record: ``SeedSequence(test_data.seed,
#: spawn_key=(NOISY_TEST_STREAM,))`` is a stream no record (``default_rng(seed)``) or
#: scenario (streams 0 and 1 of its seed) draws from.
NOISY_TEST_STREAM = 101

#: Most fits of the control model (``[models] control_fits``).
MAX_CONTROL_FITS = 20

#: Mismatch cases of the default run (factors on the SIMULATED plant, docs/design.md
#: section 3), each as sorted ``((name, factor), ...)`` pairs.
DEFAULT_MISMATCH = ((("k1", 1.1),), (("Cb1", 0.9),))

#: Hold of each setpoint of the run's mismatch scenarios (s): half the library's 200 s,
#: so the default run stays near its length; long enough for the slow level mode
#: (time constant about 55 s) to mostly settle.
MISMATCH_RUN_HOLD = 100.0

#: What the sweep varies itself: the model parameters it must not be given.
_SWEPT = ("n_output_lags", "n_input_lags", "hidden_layer_size", "random_state")


def _tuples(value):
    """Lists as tuples, recursively (hashable, as TOML arrays are read)."""
    if isinstance(value, list | tuple):
        return tuple(_tuples(v) for v in value)
    return value


def _check_fraction(name, value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not 0 < value < 1:
        raise ValueError(f"`{name}` must be a number in (0, 1); got {value!r}.")


@dataclass(frozen=True)
class NARXParams:
    """Keyword parameters of one :class:`~cstrctl.narx.NARXModel` of a run.

    Parameters
    ----------
    params : mapping of str to object
        Any of the model's keyword parameters (``hidden_layer_size``, ``loss``,
        ``random_state``, ...); the others keep the model's defaults. Checked on creation
        by the model's own checks.

    Raises
    ------
    TypeError
        If a name is not a parameter of NARXModel, or a value has the wrong type.
    ValueError
        If the model rejects a value.

    Examples
    --------
    >>> p = NARXParams({"hidden_layer_size": 5, "random_state": 0})
    >>> p.model().hidden_layer_size
    5
    """

    params: Mapping

    def __post_init__(self):
        if not isinstance(self.params, Mapping):
            raise TypeError(f"`params` must be a mapping of NARXModel parameters; got "
                            f"{type(self.params).__name__}.")
        unknown = sorted(set(self.params) - set(NARX_DEFAULTS))
        if unknown:
            raise TypeError(f"unknown NARXModel parameter(s) {unknown}; known: "
                            f"{', '.join(NARX_DEFAULTS)}.")
        params = {name: _tuples(value) for name, value in self.params.items()}
        object.__setattr__(self, "params", types.MappingProxyType(params))
        self.model()._check_params()

    def __hash__(self):
        return hash(tuple(sorted(self.params.items())))

    def model(self):
        """A new unfitted :class:`~cstrctl.narx.NARXModel` with these parameters.

        Returns
        -------
        NARXModel
        """
        return NARXModel(**self.params)

    def resolved(self):
        """Every parameter of the model, defaults included.

        Returns
        -------
        dict
        """
        return {**NARX_DEFAULTS, **self.params}


def _preset(params):
    return NARXParams({**params, "random_state": 0})


@dataclass(frozen=True, kw_only=True)
class Models:
    """The identified NARX models of a run and the one the NNMPC predicts with.

    Parameters
    ----------
    nnmpc : {'control', 'paper', 'best'}, default='control'
        The model of the NNMPC: ``'control'`` (0.2 s, a tank filter of the input as
        its memory, trained on records that reach the control region),
        ``'paper'`` (the 4-7-1 network) or ``'best'`` (needs
        ``sample_time_multiple = 1``: the controller runs at the data's sample time).
    paper : NARXParams, default=cstrctl.narx.PAPER_PARAMS, random_state=0
        The paper's 4-7-1 network, trained on the training record.
    best : NARXParams, default=cstrctl.narx.BEST_PARAMS, random_state=0
        The best recipe, trained on the best recipe's record.
    control : NARXParams, default=cstrctl.narx.CONTROL_PARAMS, random_state=0
        The NNMPC's model, trained on the training and the long-hold records.
    control_fits : int, default=4
        Fits of the control model at most, from the initial weights of ``random_state``,
        ``random_state + 1``, ...: the first whose steady states agree with the plant's
        on the control region (:func:`cstrctl.validation.check_steady_states`) is kept,
        else the first fit. Why: a fit that predicts the test record well can still rest
        where the plant does not, or with the wrong sign of the gain, on inputs its
        records hold too briefly to show it; the NNMPC's estimate and peak guard read
        that map. Over data seeds 0-4 in the default and ``--quick`` settings, 5 of the 10
        first fits fail the check and 1 of 10 after 4 fits (docs/design.md section 8).
        1 fits once, unchecked.
    """

    nnmpc: str = "control"
    paper: NARXParams = field(default_factory=lambda: _preset(PAPER_PARAMS))
    best: NARXParams = field(default_factory=lambda: _preset(BEST_PARAMS))
    control: NARXParams = field(default_factory=lambda: _preset(CONTROL_PARAMS))
    control_fits: int = 4

    def __post_init__(self):
        if self.nnmpc not in MODEL_PRESETS:
            raise ValueError(f"`nnmpc` must be one of {MODEL_PRESETS}; got {self.nnmpc!r}.")
        check_int("control_fits", self.control_fits, minimum=1, maximum=MAX_CONTROL_FITS)
        for name in MODEL_PRESETS:
            if not isinstance(getattr(self, name), NARXParams):
                raise TypeError(f"`{name}` must be a NARXParams; got "
                                f"{type(getattr(self, name)).__name__}.")


@dataclass(frozen=True, kw_only=True)
class SweepSettings:
    """The hidden-size sweep (:func:`cstrctl.narx.hidden_size_sweep`) on the training record.

    Parameters
    ----------
    hidden_sizes : tuple of int, default=(1, 2, 3, 5, 7, 10, 15)
        Hidden sizes tried.
    lag_orders : tuple of (int, int), default=((2, 2),)
        ``(n_output_lags, n_input_lags)`` pairs tried (every hidden size with each).
    criterion : {'val_one_step', 'val_k_step', 'val_free_run'}, default='val_one_step'
        Validation error that picks the best size.
    k : int, default=7
        Horizon of the k-step error (the validation's ``k`` unless set).
    random_state : int, default=0
        Seed of every network of the sweep.
    model : NARXParams, default=SWEEP_MODEL_PARAMS
        The other NARXModel parameters of every fit.
    """

    hidden_sizes: tuple = (1, 2, 3, 5, 7, 10, 15)
    lag_orders: tuple = ((2, 2),)
    criterion: str = "val_one_step"
    k: int = 7
    random_state: int = 0
    model: NARXParams = field(default_factory=lambda: NARXParams(SWEEP_MODEL_PARAMS))

    def __post_init__(self):
        for name in ("hidden_sizes", "lag_orders"):
            if not isinstance(getattr(self, name), tuple) or not getattr(self, name):
                raise ValueError(f"`{name}` must be a non-empty list; got "
                                 f"{getattr(self, name)!r}.")
        for pair in self.lag_orders:
            if not isinstance(pair, tuple) or len(pair) != 2:
                raise ValueError("`lag_orders` must be a list of [n_output_lags, "
                                 f"n_input_lags] pairs; got {list(self.lag_orders)!r}.")
        if self.criterion not in SWEEP_CRITERIA:
            raise ValueError(f"`criterion` must be one of {SWEEP_CRITERIA}; got "
                             f"{self.criterion!r}.")
        check_int("k", self.k, minimum=1)
        check_int("random_state", self.random_state, minimum=0)
        if not isinstance(self.model, NARXParams):
            raise TypeError(f"`model` must be a NARXParams; got {type(self.model).__name__}.")
        swept = [name for name in _SWEPT if name in self.model.params]
        if swept:
            raise ValueError(f"`model` must not set {swept}: the sweep sets them.")
        renamed = {"hidden_layer_size": "hidden_sizes", "n_output_lags": "lag_orders",
                   "n_input_lags": "lag_orders"}
        for na, nb in self.lag_orders:
            for h in self.hidden_sizes:
                try:  # each fit of the grid, by the model's own checks
                    NARXModel(na, nb, hidden_layer_size=h, **self.model.params)._check_params()
                except (TypeError, ValueError) as exc:
                    raise type(exc)(rename_keys(str(exc), renamed)) from exc


@dataclass(frozen=True, kw_only=True)
class ValidationSettings:
    """How the models are validated (:func:`cstrctl.validation.validate_model`).

    Parameters
    ----------
    k : int, default=7
        Horizon of the k-step-ahead predictions (the controller's ``N2``).
    max_lag : int, default=25
        Largest lag of the correlation tests.
    confidence : float, default=0.95
        Confidence level of the correlation band.
    alpha : float, default=0.05
        Level of each correlation test's verdict.
    validation_fraction : float, default=0.25
        Share of the training record and of the best recipe's record kept, as the last
        block, for validation (:meth:`cstrctl.data.IODataset.split`).
    noise_std : float, default=0.01
        Standard deviation (mol/l) of the white measurement noise on ``Cb`` of a copy of
        the test record on which every model is validated too (the correlation tests
        are meant for measured data; docs/design.md section 5). The noise is drawn from
        the test record's seed on a stream of its own, so no other record or scenario
        changes. 0 skips the noisy record.
    """

    k: int = 7
    max_lag: int = 25
    confidence: float = 0.95
    alpha: float = 0.05
    validation_fraction: float = 0.25
    noise_std: float = 0.01

    def __post_init__(self):
        check_int("k", self.k, minimum=1)
        check_int("max_lag", self.max_lag, minimum=1)
        for name in ("confidence", "alpha", "validation_fraction"):
            _check_fraction(name, getattr(self, name))
        check_finite_positive("noise_std", self.noise_std, allow_zero=True)

    def kwargs(self):
        """The keyword arguments of :func:`cstrctl.validation.validate_model`.

        Returns
        -------
        dict
        """
        return {"k": self.k, "max_lag": self.max_lag, "confidence": self.confidence,
                "alpha": self.alpha}


@dataclass(frozen=True, kw_only=True)
class PISettings:
    """The PI baseline: :meth:`cstrctl.controllers.PIController.simc` settings.

    Its sample time is the data's, its bounds the plant's.

    Parameters
    ----------
    w1 : float, default=1.0
        Input of the operating point the SIMC rules are applied at (l/s).
    tau_c : float, default=2.0
        Closed-loop time constant (s).
    anti_windup : {'conditional', 'back-calculation', 'none'}, default='conditional'
        Anti-windup scheme.
    tracking_time : float, optional
        Tracking time of back-calculation (s); the integral time when omitted.
    strict : bool, default=False
        Raise on a failed step instead of applying the fallback input.
    """

    w1: float = 1.0
    tau_c: float = 2.0
    anti_windup: str = "conditional"
    tracking_time: float | None = None
    strict: bool = False

    def __post_init__(self):
        check_finite_positive("w1", self.w1, allow_zero=True)
        check_finite_positive("tau_c", self.tau_c)
        # the controller's own checks of the other settings (gain and Ti come from SIMC)
        PIController(gain=1.0, integral_time=1.0, anti_windup=self.anti_windup,
                     tracking_time=self.tracking_time, strict=self.strict)

    def kwargs(self):
        """The keyword arguments of :meth:`~cstrctl.controllers.PIController.simc`.

        Returns
        -------
        dict
        """
        return {"w1": self.w1, "tau_c": self.tau_c, "anti_windup": self.anti_windup,
                "tracking_time": self.tracking_time, "strict": self.strict}


@dataclass(frozen=True, kw_only=True)
class ScenarioSettings:
    """Which closed-loop scenarios to run, how long, with which seed.

    Parameters
    ----------
    names : tuple of str, default=all five
        Scenarios of :func:`cstrctl.scenarios.scenario`: ``matlab-demo``, ``steps``,
        ``disturbance``, ``near-peak``, ``falling-branch``, placed inside the run's
        plant's reachable range (:func:`cstrctl.scenarios.map_setpoints`); may be empty
        when `custom` or `mismatch` gives a scenario.
    duration : float, default=0.0
        Length of every scenario (s); 0 keeps each scenario's own length (a mismatch
        scenario's is then five holds of `mismatch_hold`).
    seed : int, default=0
        Random references, disturbances and measurement noise of the scenarios.
    mismatch : tuple, default=({"k1": 1.1}, {"Cb1": 0.9})
        Plant-mismatch cases, each a table of factors on the simulated plant's
        parameters (names from ``MISMATCH_PARAMETERS``, factors in the open interval
        ``MISMATCH_RANGE``; checked by :class:`cstrctl.scenarios.Scenario`). Each becomes
        a :func:`cstrctl.scenarios.mismatch_scenario` named ``"mismatch <label>"``
        (:func:`cstrctl.scenarios.mismatch_label`); empty runs none. Stored as sorted
        ``((name, factor), ...)`` pairs.
    mismatch_hold : float, default=100.0
        Hold of each of the five setpoints of a mismatch scenario (s) when `duration`
        is 0; with a `duration`, each hold is a fifth of it.
    custom : tuple of mapping, default=()
        The run's own scenarios (TOML ``[[scenarios.custom]]``), each a table of
        :meth:`cstrctl.scenarios.Scenario.from_dict` (keys of
        :data:`cstrctl.scenarios.SCENARIO_KEYS`: ``name`` and ``setpoints`` required,
        ``hold`` in s, ``x0``, ``u_prev``, ``noise_std``, ``seed``, ``cb1_steps``,
        ``w2_steps``, ``plant_mismatch``, ``bad_samples``, ``bad_sample_rate``,
        ``bad_value``, ``description``), run by every controller after the named ones;
        setpoints in mol/l as given, the seed `seed` unless the table sets one, cut or
        extended to `duration` when it is set. Names must differ from each other, from
        the presets and from the mismatch scenarios. Checked here except the start
        (which needs the plant: :meth:`custom_scenarios`). Stored as tuples of
        ``(key, value)`` pairs.
    """

    names: tuple = SCENARIOS
    duration: float = 0.0
    seed: int = 0
    mismatch: tuple = DEFAULT_MISMATCH
    mismatch_hold: float = MISMATCH_RUN_HOLD
    custom: tuple = ()

    def __post_init__(self):
        if not isinstance(self.names, tuple):
            raise ValueError(f"`names` must be a list of {SCENARIOS}; got {self.names!r}.")
        for name in self.names:
            if name not in SCENARIOS:
                raise ValueError(f"`names` must be one of {SCENARIOS}; got {name!r}.")
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"`names` must be a list without repetitions; got "
                             f"{list(self.names)!r}.")
        check_finite_positive("duration", self.duration, allow_zero=True)
        check_int("seed", self.seed, minimum=0)
        check_finite_positive("mismatch_hold", self.mismatch_hold)
        object.__setattr__(self, "mismatch", _check_mismatch_cases(self.mismatch))
        taken = {*SCENARIOS, *(f"mismatch {mismatch_label(m)}" for m in self.mismatch)}
        object.__setattr__(self, "custom", _check_custom(self.custom, taken))
        if not (self.names or self.mismatch or self.custom):
            raise ValueError("`names`, `mismatch` and `custom` are all empty: the run needs "
                             "at least one scenario.")

    def n_samples(self, dt):
        """Samples of every scenario at sample time `dt` (s), or None for their own.

        Parameters
        ----------
        dt : float
            Sample time (s).

        Returns
        -------
        int or None
            ``max(round(duration / dt), 2)``; None when `duration` is 0.
        """
        return max(round(self.duration / dt), 2) if self.duration > 0 else None

    def hold(self):
        """Hold of each setpoint of the mismatch scenarios (s).

        Returns
        -------
        float
            ``duration / 5`` with a `duration`, else `mismatch_hold`.
        """
        if self.duration > 0:
            return self.duration / len(MISMATCH_SETPOINTS)
        return self.mismatch_hold

    def selection(self, names):
        """The changes that keep only the scenarios `names`, for ``RunConfig.replace``.

        Parameters
        ----------
        names : sequence of str
            Scenario names, in order: presets, ``custom`` tables' names and mismatch
            scenarios' names (``"mismatch k1 x1.1"``).

        Returns
        -------
        dict
            ``{"names": ..., "custom": [...], "mismatch": [...]}``, the tables as
            :meth:`Scenario.from_dict` takes them.

        Raises
        ------
        ValueError
            If a name is none of this setting's scenarios.
        """
        custom = {dict(pairs)["name"]: _thaw(pairs) for pairs in self.custom}
        mismatch = {f"mismatch {mismatch_label(m)}": dict(m) for m in self.mismatch}
        known = [*SCENARIOS, *custom, *mismatch]
        for name in names:
            if name not in known:
                raise ValueError(f"invalid choice {name!r} (choose from "
                                 f"{', '.join(map(repr, known))}).")
        return {"names": tuple(n for n in names if n in SCENARIOS),
                "custom": [custom[n] for n in names if n in custom],
                "mismatch": [mismatch[n] for n in names if n in mismatch]}

    def mismatch_scenarios(self, plant, dt):
        """The mismatch scenarios: one per case, in order, named by its label.

        Parameters
        ----------
        plant : CSTR
            The nominal plant (the controllers'); each case's true plant is it with the
            factors applied, and the scenario starts at rest on the true plant.
        dt : float
            Sample time (s).

        Returns
        -------
        dict
            ``{name: Scenario}``.

        Raises
        ------
        ValueError
            Naming `mismatch`, if a case's scenario is invalid (too long, or an invalid
            true plant).
        """
        out = {}
        for factors in self.mismatch:
            try:
                sc = mismatch_scenario(factors, plant=plant, hold=self.hold(), dt=dt,
                                       seed=self.seed)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"`mismatch` case {mismatch_label(factors)!r} gives no "
                                 f"valid scenario: {exc}") from exc
            out[sc.name] = sc
        return out

    def custom_scenarios(self, plant, dt):
        """The run's own scenarios (`custom`), in order, by name.

        Parameters
        ----------
        plant : CSTR
            The nominal plant; a table's start at rest is computed on it (with the
            table's ``plant_mismatch``).
        dt : float
            Sample time (s).

        Returns
        -------
        dict
            ``{name: Scenario}``.

        Raises
        ------
        ValueError, TypeError
            Naming ``custom[i].key``, if a table gives no valid scenario on this plant.
        """
        out, n = {}, self.n_samples(dt)
        for i, pairs in enumerate(self.custom):
            table = _thaw(pairs)
            with _naming(i, table):
                sc = Scenario.from_dict(table, plant=plant, dt=dt, seed=self.seed)
                if n is not None:
                    sc = sc.with_changes(n_samples=n, reference=_resize(sc.reference, n))
            out[sc.name] = sc
        return out


class _naming:
    """Re-raise a scenario table's error with its keys written ``custom[i].key``."""

    def __init__(self, index, table):
        self.index, self.keys = index, {*SCENARIO_KEYS, *table}

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, traceback):
        if exc is None or not isinstance(exc, TypeError | ValueError):
            return False
        message = rename_keys(str(exc), {key: f"custom[{self.index}].{key}"
                                         for key in self.keys})
        if message == str(exc):
            message = f"`custom[{self.index}]`: {message}"
        raise type(exc)(message) from exc


def _freeze(value):
    """A TOML value as a hashable one: lists as tuples, tables as sorted pairs."""
    if isinstance(value, Mapping):
        return tuple(sorted((k, _freeze(v)) for k, v in value.items()))
    if isinstance(value, list | tuple):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(pairs):
    """A stored scenario table as the mapping :meth:`Scenario.from_dict` takes."""
    table = dict(pairs)
    if "plant_mismatch" in table:
        table["plant_mismatch"] = dict(table["plant_mismatch"])
    return table


def _check_custom(tables, taken):
    """The `custom` tables, checked (all but the start) and frozen."""
    if not isinstance(tables, tuple):
        raise TypeError(f"`custom` must be a list of scenario tables; got "
                        f"{type(tables).__name__}.")
    out, names = [], set()
    for i, table in enumerate(tables):
        if isinstance(table, tuple):   # stored pairs (a copy of a built setting)
            table = _thaw(table)
        if not isinstance(table, Mapping):
            raise TypeError(f"`custom[{i}]` must be a table of {', '.join(SCENARIO_KEYS)} "
                            f"([[scenarios.custom]]); got {type(table).__name__}.")
        with _naming(i, table):
            # every key but the start, which needs the plant: a provisional x0
            Scenario.from_dict({"x0": (1.0, 1.0), **table})
        name = table["name"]
        if name in taken or name in names:
            other = "a preset or mismatch scenario" if name in taken else "another one"
            raise ValueError(f"`custom[{i}].name` = {name!r} is already the name of {other}; "
                             f"give it another.")
        names.add(name)
        out.append(tuple((key, _freeze(value)) for key, value in table.items()))
    return tuple(out)


def _check_mismatch_cases(cases):
    """Mismatch cases as sorted ``((name, factor), ...)`` tuples, checked by Scenario."""
    if not isinstance(cases, tuple):
        raise TypeError(f"`mismatch` must be a list of tables of factors; got "
                        f"{type(cases).__name__}.")
    order = {name: i for i, name in enumerate(MISMATCH_PARAMETERS)}
    out = []
    for i, case in enumerate(cases):
        try:
            pairs = Scenario(name="check", n_samples=1, x0=(1.0, 1.0), reference=(1.0,),
                             plant_mismatch=case).plant_mismatch
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"`mismatch` entry {i} ({case!r}): {exc}") from exc
        pairs = tuple(sorted(pairs, key=lambda item: order[item[0]]))
        if pairs in out:
            raise ValueError(f"`mismatch` must be a list without repetitions; entry {i} "
                             f"({mismatch_label(pairs)}) repeats an earlier one.")
        out.append(pairs)
    return tuple(out)
