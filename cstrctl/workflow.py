"""The whole workflow behind ``cstrctl run``: configuration, stages and their outputs.

A run generates identification data on the simulated CSTR, fits the NARX model (the
paper's 4-7-1 structure and the best structure of a sweep), validates both (one-step,
k-step and free-run errors, Billings and Voon correlation tests), runs every controller
(NNMPC, linearised MPC, PI, ideal NMPC and the open loop) on every scenario, and writes
``report.pdf``, ``summary.json`` and the figures as PNG files into one folder.

The configuration is one frozen :class:`RunConfig` of frozen sections, loadable from
TOML; every value is checked before any work starts.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import tomllib
import types
import typing
from dataclasses import dataclass, field

from cstrctl.plant import CSTRParams
from cstrctl.simulation import SCENARIOS as SCENARIO_PRESETS

__all__ = [
    "CONTROLLERS",
    "SCENARIOS",
    "STAGES",
    "ConfigError",
    "ControllerSection",
    "DataSection",
    "NetworkSection",
    "RunConfig",
    "RunResult",
    "ScenarioSection",
    "SeedSection",
    "SteadyStateMap",
    "TrainingSection",
    "ValidationSection",
    "execute",
    "git_commit",
    "load_config",
    "make_controllers",
    "make_scenarios",
    "run",
    "run_metadata",
    "stage_closed_loop",
    "stage_data",
    "stage_identification",
    "stage_validation",
    "summary_dict",
]

#: Controller names, in the order of the report and of ``summary.json``.
CONTROLLERS = ("nnmpc", "lmpc", "pi", "nmpc", "open-loop")

#: Scenario names known to the workflow (defined in :mod:`cstrctl.simulation`).
SCENARIOS = tuple(SCENARIO_PRESETS)


class ConfigError(ValueError):
    """A configuration value or key is wrong; the message names the key."""


# ----------------------------------------------------------------------------- checks
def _fail(key, expected, got):
    raise ConfigError(f"`{key}` must be {expected}; got {got!r}.")


def _int(key, value, minimum=None):
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        _fail(key, "an integer", value)
    if minimum is not None and value < minimum:
        _fail(key, f"an integer >= {minimum}", value)


def _real(key, value, *, low=None, high=None, low_open=False, high_open=False):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not math.isfinite(value):
        _fail(key, "a finite number", value)
    if low is not None and (value < low or (low_open and value == low)):
        _fail(key, f"a number {'>' if low_open else '>='} {low}", value)
    if high is not None and (value > high or (high_open and value == high)):
        _fail(key, f"a number {'<' if high_open else '<='} {high}", value)


def _choice(key, value, choices):
    if value not in choices:
        _fail(key, f"one of {tuple(choices)}", value)


def _int_tuple(key, value, minimum=1):
    if not isinstance(value, tuple) or not value:
        _fail(key, "a non-empty list of integers", value)
    for item in value:
        _int(key, item, minimum)


# --------------------------------------------------------------------------- sections
@dataclass(frozen=True, kw_only=True)
class DataSection:
    """Identification experiment and the test record.

    Parameters
    ----------
    n_samples : int, default=8000
        Training record length (MATLAB's default); its last `validation_fraction` is the
        validation block.
    test_n_samples : int, default=10000
        Length of the separate test record (another seed, see :class:`SeedSection`); long
        enough for the correlation tests of the best model at its 5 s sample time.
    best_n_samples : int, default=100000
        Record of the best recipe (:data:`cstrctl.narx.BEST_DATA`); its last
        `validation_fraction` is its validation block.
    control_n_samples : int, default=50000
        Long-hold record (holds up to 100 s, :data:`cstrctl.narx.CONTROL_DATA`) that the
        NNMPC's control model is trained on besides the training record; a separate
        record a fifth as long (seed ``seeds.control_data + 1``) is its validation block.
    dt : float, default=0.2
        Sample time (s).
    excitation : {'random_steps', 'aprbs', 'prbs'}, default='random_steps'
        Input signal of the experiment.
    hold_min, hold_max : float, default=5.0, 20.0
        Hold durations of the random steps (s).
    noise_std : float, default=0.0
        Measurement noise on ``Cb`` (mol/l).
    validation_fraction : float, default=0.25
        Share of the training record kept, as the last block, for validation.
    """

    n_samples: int = 8000
    test_n_samples: int = 10000
    best_n_samples: int = 100_000
    control_n_samples: int = 50_000
    dt: float = 0.2
    excitation: str = "random_steps"
    hold_min: float = 5.0
    hold_max: float = 20.0
    noise_std: float = 0.0
    validation_fraction: float = 0.25

    def __post_init__(self):
        _int("data.n_samples", self.n_samples, 200)
        _int("data.test_n_samples", self.test_n_samples, 100)
        _int("data.best_n_samples", self.best_n_samples, 200)
        _int("data.control_n_samples", self.control_n_samples, 5000)
        _real("data.dt", self.dt, low=0, low_open=True)
        _choice("data.excitation", self.excitation, ("random_steps", "aprbs", "prbs"))
        _real("data.hold_min", self.hold_min, low=0, low_open=True)
        _real("data.hold_max", self.hold_max, low=self.hold_min)
        _real("data.noise_std", self.noise_std, low=0)
        _real("data.validation_fraction", self.validation_fraction, low=0, high=1,
              low_open=True, high_open=True)


@dataclass(frozen=True, kw_only=True)
class NetworkSection:
    """The NARX structures: the paper's, the best recipe, and the sweep's candidates.

    Parameters
    ----------
    n_hidden : int, default=7
        Hidden tanh units of the paper's network (4-7-1).
    n_output_lags, n_input_lags : int, default=2
        Lags ``na`` and ``nb`` of the paper's network.
    input_delay : int, default=0
        Input delay ``nk`` of every network.
    activation : {'tanh', 'logistic'}, default='tanh'
        Hidden activation of every network.
    best_n_hidden, best_n_output_lags, best_n_input_lags : int, default=7, 2, 40
        Structure of the best recipe (:data:`cstrctl.narx.BEST_PARAMS`).
    best_sample_time_multiple : int, default=25
        The best model's sample time in data samples (25 x 0.2 s = 5 s); its k-step and
        free-run errors are at that sample time.
    best_loss : {'one_step', 'k_step', 'free_run'}, default='one_step'
        Training loss of the best recipe.
    sweep_hidden : list of int, default=[1, 2, 3, 5, 7, 10, 15]
        Hidden sizes of the sweep (:func:`cstrctl.narx.hidden_size_sweep`) on the paper's
        data and lags.
    sweep_output_lags, sweep_input_lags : list of int, default=[2]
        Lags of the sweep (every pair is tried).
    """

    n_hidden: int = 7
    n_output_lags: int = 2
    n_input_lags: int = 2
    input_delay: int = 0
    activation: str = "tanh"
    best_n_hidden: int = 7
    best_n_output_lags: int = 2
    best_n_input_lags: int = 40
    best_sample_time_multiple: int = 25
    best_loss: str = "one_step"
    sweep_hidden: tuple = (1, 2, 3, 5, 7, 10, 15)
    sweep_output_lags: tuple = (2,)
    sweep_input_lags: tuple = (2,)

    def __post_init__(self):
        for name in ("n_hidden", "n_output_lags", "n_input_lags", "best_n_hidden",
                     "best_n_output_lags", "best_n_input_lags", "best_sample_time_multiple"):
            _int(f"network.{name}", getattr(self, name), 1)
        _int("network.input_delay", self.input_delay, 0)
        _choice("network.activation", self.activation, ("tanh", "logistic"))
        _choice("network.best_loss", self.best_loss, ("one_step", "k_step", "free_run"))
        _int_tuple("network.sweep_hidden", self.sweep_hidden)
        _int_tuple("network.sweep_output_lags", self.sweep_output_lags)
        _int_tuple("network.sweep_input_lags", self.sweep_input_lags)


@dataclass(frozen=True, kw_only=True)
class TrainingSection:
    """How the networks are trained (see :class:`cstrctl.narx.NARXModel`).

    Parameters
    ----------
    sklearn_max_iter : int, default=200
        Iterations of scikit-learn's ``MLPRegressor`` (the initial fit).
    lm_max_iter : int, default=200
        Residual evaluations of the Levenberg-Marquardt refinement (MATLAB's ``trainlm``,
        200 epochs).
    alpha : float, default=1e-4
        Weight decay.
    horizon : int, default=7
        Window of the multi-step losses (``network.best_loss``), the controller's ``N2``.
    window_stride : int, default=1
        Spacing of the k-step windows (samples).
    multistep_max_iter : int, default=100
        Residual evaluations of the multi-step LM stage.
    best_lm_max_iter : int, default=600
        Residual evaluations of the best recipe's LM (:data:`cstrctl.narx.BEST_PARAMS`).
    sweep_criterion : {'val_one_step', 'val_k_step', 'val_free_run'}, default='val_one_step'
        Validation error that picks the sweep's best hidden size.
    """

    sklearn_max_iter: int = 200
    lm_max_iter: int = 200
    alpha: float = 1e-4
    horizon: int = 7
    window_stride: int = 1
    multistep_max_iter: int = 100
    best_lm_max_iter: int = 600
    sweep_criterion: str = "val_one_step"

    def __post_init__(self):
        _int("training.sklearn_max_iter", self.sklearn_max_iter, 1)
        _int("training.lm_max_iter", self.lm_max_iter, 0)
        _real("training.alpha", self.alpha, low=0)
        _int("training.horizon", self.horizon, 1)
        _int("training.window_stride", self.window_stride, 1)
        _int("training.multistep_max_iter", self.multistep_max_iter, 0)
        _int("training.best_lm_max_iter", self.best_lm_max_iter, 0)
        _choice("training.sweep_criterion", self.sweep_criterion,
                ("val_one_step", "val_k_step", "val_free_run"))


@dataclass(frozen=True, kw_only=True)
class ValidationSection:
    """Validation settings.

    Parameters
    ----------
    k_step : int, default=7
        Horizon of the k-step-ahead prediction (the controller's ``N2`` by default).
    max_lag : int, default=25
        Largest lag of the Billings and Voon correlation tests.
    """

    k_step: int = 7
    max_lag: int = 25

    def __post_init__(self):
        _int("validation.k_step", self.k_step, 1)
        _int("validation.max_lag", self.max_lag, 1)


@dataclass(frozen=True, kw_only=True)
class ControllerSection:
    """Horizons and weights shared by the model-predictive controllers.

    Parameters
    ----------
    N1 : int, default=1
        First predicted sample of the tracking term.
    N2 : int, default=7
        Prediction horizon.
    Nu : int, default=2
        Control horizon (free moves), ``Nu <= N2``.
    rho : float, default=0.05
        Weight of the squared input moves.
    method : str, default='gauss-newton'
        Optimiser of the NNMPC and the ideal NMPC (see
        :class:`~cstrctl.controllers.NNMPC`).
    nnmpc_model : {'control', 'paper', 'best'}, default='control'
        Which identified network the NNMPC predicts with: ``'control'`` is
        :func:`cstrctl.narx.fit_control_model` (0.2 s, block-averaged input memory,
        trained on the horizon's errors on records that reach the control region);
        ``'paper'`` the 4-7-1 network; ``'best'`` needs
        ``network.best_sample_time_multiple = 1`` (the controller runs at the data's
        sample time).
    bias_correction : {'none', 'one-step', 'parallel'}, default='none'
        Output-bias correction of the NNMPC (see :class:`~cstrctl.controllers.NNMPC`).
    pi_tau_c : float, default=2.0
        Closed-loop time constant (s) of the SIMC tuning of the PI controller.
    lmpc_operating_input : float, default=1.0
        Input ``w1`` (l/s) of the steady state the linear MPC is linearised at.
    """

    N1: int = 1
    N2: int = 7
    Nu: int = 2
    rho: float = 0.05
    method: str = "gauss-newton"
    nnmpc_model: str = "control"
    bias_correction: str = "none"
    pi_tau_c: float = 2.0
    lmpc_operating_input: float = 1.0

    def __post_init__(self):
        _int("controller.N1", self.N1, 1)
        _int("controller.N2", self.N2, 1)
        _int("controller.Nu", self.Nu, 1)
        if self.N2 < self.N1:
            raise ConfigError(f"`controller.N2` must be >= `controller.N1`; got "
                              f"N1={self.N1}, N2={self.N2}.")
        if self.N2 < self.Nu:
            raise ConfigError(f"`controller.N2` must be >= `controller.Nu` (no more free "
                              f"moves than predicted samples); got N2={self.N2}, "
                              f"Nu={self.Nu}.")
        _real("controller.rho", self.rho, low=0)
        _choice("controller.method", self.method,
                ("L-BFGS-B", "SLSQP", "trf", "gauss-newton", "matlab"))
        _choice("controller.nnmpc_model", self.nnmpc_model, ("control", "paper", "best"))
        _choice("controller.bias_correction", self.bias_correction,
                ("none", "one-step", "parallel"))
        _real("controller.pi_tau_c", self.pi_tau_c, low=0, low_open=True)
        _real("controller.lmpc_operating_input", self.lmpc_operating_input, low=0)


@dataclass(frozen=True, kw_only=True)
class ScenarioSection:
    """Which closed-loop scenarios to run.

    Parameters
    ----------
    names : list of str, default=all five
        Scenarios of :mod:`cstrctl.simulation`: ``matlab-demo``, ``steps``,
        ``disturbance``, ``near-peak``, ``falling-branch``.
    duration : float, default=0.0
        Length of every scenario (s); 0 keeps each scenario's own length.
    """

    names: tuple = SCENARIOS
    duration: float = 0.0

    def __post_init__(self):
        if not isinstance(self.names, tuple) or not self.names:
            _fail("scenarios.names", f"a non-empty list of {SCENARIOS}", self.names)
        for name in self.names:
            _choice("scenarios.names", name, SCENARIOS)
        if len(set(self.names)) != len(self.names):
            _fail("scenarios.names", "a list without repetitions", list(self.names))
        _real("scenarios.duration", self.duration, low=0)


@dataclass(frozen=True, kw_only=True)
class SeedSection:
    """Every seed of a run.

    Parameters
    ----------
    data : int, default=0
        Training record (MATLAB's example: seed 0, 8000 samples).
    test_data : int, default=1
        Test record.
    best_data : int, default=2
        Record of the best recipe (:data:`cstrctl.narx.BEST_DATA`).
    control_data : int, default=10
        Long-hold record of the control model (its validation record: this seed + 1).
    training : int, default=0
        Network initialisation.
    scenarios : int, default=0
        Random references, disturbances and measurement noise of the scenarios.
    """

    data: int = 0
    test_data: int = 1
    best_data: int = 2
    control_data: int = 10
    training: int = 0
    scenarios: int = 0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            _int(f"seeds.{f.name}", getattr(self, f.name), 0)


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything a ``cstrctl run`` depends on, section by section.

    Every section is a frozen dataclass validated on creation; :func:`load_config` reads
    the same structure from TOML (one table per section, e.g. ``[controller]``).

    Parameters
    ----------
    plant : CSTRParams
    data : DataSection
    network : NetworkSection
    training : TrainingSection
    validation : ValidationSection
    controller : ControllerSection
    scenarios : ScenarioSection
    seeds : SeedSection

    Examples
    --------
    >>> config = RunConfig.from_dict({"controller": {"N2": 10, "rho": 0.1}})
    >>> config.controller.N2, config.controller.Nu
    (10, 2)
    >>> RunConfig.from_dict({"controller": {"N2": 1}})
    Traceback (most recent call last):
    ...
    cstrctl.workflow.ConfigError: `controller.N2` must be >= `controller.Nu` (no more ...
    """

    plant: CSTRParams = field(default_factory=CSTRParams)
    data: DataSection = field(default_factory=DataSection)
    network: NetworkSection = field(default_factory=NetworkSection)
    training: TrainingSection = field(default_factory=TrainingSection)
    validation: ValidationSection = field(default_factory=ValidationSection)
    controller: ControllerSection = field(default_factory=ControllerSection)
    scenarios: ScenarioSection = field(default_factory=ScenarioSection)
    seeds: SeedSection = field(default_factory=SeedSection)

    def __post_init__(self):
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            if not isinstance(getattr(self, f.name), hints[f.name]):
                raise ConfigError(f"`{f.name}` must be a {hints[f.name].__name__}; got "
                                  f"{type(getattr(self, f.name)).__name__}.")
        self._check_record_lengths()
        if self.controller.nnmpc_model == "best" and self.network.best_sample_time_multiple != 1:
            raise ConfigError(
                "`controller.nnmpc_model` = 'best' needs `network.best_sample_time_multiple` "
                "= 1 (the NNMPC runs at the data's sample time); got "
                f"best_sample_time_multiple={self.network.best_sample_time_multiple}.")

    def _check_record_lengths(self):
        """Every record must be long enough for the validation of the model it tests."""
        from cstrctl.narx import CONTROL_PARAMS

        d, net, v = self.data, self.network, self.validation
        need_corr = 4 * (v.max_lag + 1)  # cstrctl.validation's minimum for the tests
        n_blocks, block_length = CONTROL_PARAMS["input_blocks"]
        models = {"paper": (1, max(net.n_output_lags, net.n_input_lags + net.input_delay)),
                  "best": (net.best_sample_time_multiple,
                           max(net.best_n_output_lags,
                               net.best_n_input_lags + net.input_delay)),
                  "control": (1, CONTROL_PARAMS["n_input_lags"] + n_blocks * block_length)}
        records = {"paper": (("data.n_samples", d.n_samples),
                             ("data.test_n_samples", d.test_n_samples)),
                   "best": (("data.best_n_samples", d.best_n_samples),
                            ("data.test_n_samples", d.test_n_samples)),
                   "control": (("data.control_n_samples", d.control_n_samples),
                               ("data.test_n_samples", d.test_n_samples))}
        for name, (multiple, max_lag) in models.items():
            for key, n in records[name]:
                if key == "data.test_n_samples":
                    blocks = [n]
                elif key == "data.control_n_samples":
                    blocks = [n // 5]  # its held-out validation record
                else:
                    blocks = [round(n * (1 - d.validation_fraction)),
                              round(n * d.validation_fraction)]
                shortest = min(blocks) // multiple
                need = max_lag + max(need_corr, v.k_step)
                if shortest < need:
                    raise ConfigError(
                        f"`{key}` = {n} is too short to validate the {name} model: its "
                        f"shortest block has {shortest} samples at the model's sample time "
                        f"({multiple} x data.dt), and max_lag_ {max_lag} plus "
                        f"4 (validation.max_lag + 1) = {need_corr} correlation samples need "
                        f"{need}.")

    # ----------------------------------------------------------------- building
    @classmethod
    def from_dict(cls, mapping):
        """Build from nested mappings (the parsed TOML); unknown keys are errors.

        Raises
        ------
        ConfigError
            Naming the key: unknown sections or keys, wrong types, bad values.
        """
        if not isinstance(mapping, dict):
            raise ConfigError(f"a configuration must be a table of sections; got "
                              f"{type(mapping).__name__}.")
        hints = typing.get_type_hints(cls)
        sections = {}
        for name, table in mapping.items():
            if name not in hints:
                raise ConfigError(f"unknown configuration section `{name}`; known sections: "
                                  f"{', '.join(hints)}.")
            if not isinstance(table, dict):
                raise ConfigError(f"`{name}` must be a table (a [{name}] section); got "
                                  f"{type(table).__name__}.")
            sections[name] = _build_section(name, hints[name], table)
        return cls(**sections)

    def to_dict(self):
        """The configuration as nested JSON/TOML-friendly dicts (tuples as lists)."""
        def plain(value):
            if isinstance(value, tuple):
                return [plain(v) for v in value]
            return value

        return {f.name: {k: plain(v) for k, v in dataclasses.asdict(getattr(self, f.name))
                         .items()} for f in dataclasses.fields(self)}

    def replace(self, **sections):
        """A copy with whole sections replaced, or ``section={key: value}`` changes."""
        changes = {}
        for name, value in sections.items():
            current = getattr(self, name)
            changes[name] = (dataclasses.replace(current, **value)
                             if isinstance(value, dict) else value)
        return dataclasses.replace(self, **changes)

    def quick(self):
        """The ``--quick`` variant: small enough to run in well under a minute.

        Changes (documented in the README): 3000 training samples, a 5000-sample test
        record, 20000 samples for the best recipe, the sweep reduced to hidden sizes 3
        and 7, fewer training iterations (sklearn 100, LM 50, best recipe 100), 15 000
        long-hold samples for the control model, every scenario cut to 40 s.
        """
        return self.replace(
            data={"n_samples": 3000, "test_n_samples": 5000, "best_n_samples": 20_000,
                  "control_n_samples": 15_000},
            network={"sweep_hidden": (3, 7), "sweep_output_lags": (2,),
                     "sweep_input_lags": (2,)},
            training={"sklearn_max_iter": 100, "lm_max_iter": 50, "multistep_max_iter": 30,
                      "best_lm_max_iter": 100},
            scenarios={"duration": 40.0})


def _build_section(name, cls, table):
    """One section from a TOML table, with the key named in every error."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    values = {}
    for key, value in table.items():
        full = f"{name}.{key}"
        if key not in fields:
            raise ConfigError(f"unknown configuration key `{full}`; known keys of [{name}]: "
                              f"{', '.join(fields)}.")
        values[key] = _coerce(full, hints[key], value, fields[key].default)
    try:
        return cls(**values)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        message = str(exc)
        for key in fields:  # name the key in full: `Cb1` -> `plant.Cb1`
            message = message.replace(f"`{key}`", f"`{name}.{key}`")
        raise ConfigError(f"[{name}] {message}") from exc


def _coerce(key, hint, value, default):
    """Check a TOML value against a field's type; TOML arrays become tuples."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        allowed = tuple(t for t in typing.get_args(hint) if t is not type(None))
    else:
        allowed = (hint,)
    if tuple in allowed or isinstance(default, tuple):
        if not isinstance(value, list):
            _fail(key, "a list", value)
        return tuple(value)
    if float in allowed:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            _fail(key, "a number", value)
        return float(value)
    if int in allowed:
        if isinstance(value, bool) or not isinstance(value, int):
            _fail(key, "an integer", value)
        return value
    if bool in allowed:
        if not isinstance(value, bool):
            _fail(key, "true or false", value)
        return value
    if str in allowed:
        if not isinstance(value, str):
            _fail(key, "a string", value)
        return value
    return value


def load_config(path=None):
    """Read a :class:`RunConfig` from a TOML file (defaults for everything not given).

    Parameters
    ----------
    path : str or os.PathLike, optional
        TOML file with optional tables ``[plant]``, ``[data]``, ``[network]``,
        ``[training]``, ``[validation]``, ``[controller]``, ``[scenarios]``, ``[seeds]``.
        None gives the defaults.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ConfigError
        If the file is not valid TOML, or a key is unknown or a value is bad (the message
        names the key).
    """
    if path is None:
        return RunConfig()
    path = os.fspath(path)
    with open(path, "rb") as fh:
        try:
            mapping = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    try:
        return RunConfig.from_dict(mapping)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


# ------------------------------------------------------------------------ results
@dataclass(frozen=True, kw_only=True, eq=False)
class SteadyStateMap:
    """Every steady state of the plant over the input range, with the peak and the gain.

    Attributes
    ----------
    w1 : ndarray, shape (n,)
        Inputs (l/s).
    Cb : ndarray, shape (n, 3)
        Steady-state concentrations sorted by decreasing value (NaN where a branch does not
        exist: one steady state below ``w1`` of about 3.61, three above).
    gain : ndarray, shape (n,)
        Steady-state gain ``dCb_ss/dw1`` of the upper branch.
    peak : SteadyState
        Maximum of the upper branch, where the gain changes sign.
    """

    w1: object
    Cb: object
    gain: object
    peak: object

    @classmethod
    def from_plant(cls, plant, n_points=400):
        """Sample the steady states of `plant` (a :class:`cstrctl.CSTR`) on its input range."""
        import numpy as np

        p = plant.params
        w1 = np.linspace(max(p.u_min, 1e-3), p.u_max, n_points)
        Cb = np.full((n_points, 3), np.nan)
        for i, w in enumerate(w1):
            values = [s.Cb for s in plant.steady_states(w)][:3]
            Cb[i, :len(values)] = values
        gain = np.gradient(Cb[:, 0], w1)
        return cls(w1=w1, Cb=Cb, gain=gain, peak=plant.peak())

    def summary(self):
        """One readable line."""
        return (f"SteadyStateMap: peak Cb = {self.peak.Cb:.4f} mol/l at w1 = "
                f"{self.peak.w1:.4f} l/s; gain {self.gain[0]:+.3g} at w1 = {self.w1[0]:.3g}, "
                f"{self.gain[-1]:+.3g} at w1 = {self.w1[-1]:.3g}")

    def plot(self):
        """Steady-state concentration (all branches) and gain against ``w1``.

        Returns
        -------
        matplotlib.figure.Figure
        """
        import matplotlib.pyplot as plt
        import numpy as np

        fig, (ax, axg) = plt.subplots(2, 1, sharex=True, figsize=(8, 6),
                                      gridspec_kw={"height_ratios": [3, 2]})
        labels = ("upper branch", "middle branch (unstable)", "lower branch")
        styles = ("-", "--", ":")
        for j in range(3):
            if np.any(np.isfinite(self.Cb[:, j])):
                ax.plot(self.w1, self.Cb[:, j], styles[j], color="C0", label=labels[j])
        ax.plot(self.peak.w1, self.peak.Cb, "o", color="C3",
                label=f"peak: $C_b$ = {self.peak.Cb:.3f} at $w_1$ = {self.peak.w1:.3f}")
        ax.axvline(self.peak.w1, color="C3", lw=0.8, ls=":")
        ax.set_ylabel("steady-state $C_b$ (mol/l)")
        ax.set_title("Steady-state map of the CSTR")
        ax.legend(loc="center left", bbox_to_anchor=(0.68, 0.45), fontsize=7)
        zoom = ax.inset_axes((0.22, 0.1, 0.4, 0.5))
        zoom.plot(self.w1, self.Cb[:, 0], color="C0")
        zoom.plot(self.peak.w1, self.peak.Cb, "o", color="C3")
        zoom.axvline(self.peak.w1, color="C3", lw=0.8, ls=":")
        zoom.set_xlim(0.5, self.w1[-1])
        zoom.set_ylim(self.Cb[-1, 0] - 0.3, self.peak.Cb + 0.2)
        zoom.set_title("upper branch near the peak", fontsize=7)
        zoom.tick_params(labelsize=7)
        axg.plot(self.w1, self.gain, color="C1")
        axg.axhline(0.0, color="0.4", lw=0.8)
        axg.axvline(self.peak.w1, color="C3", lw=0.8, ls=":", label="gain sign change")
        axg.set_yscale("symlog", linthresh=1.0)
        axg.set_ylabel("gain $dC_b/dw_1$ (mol s/l$^2$)")
        axg.set_xlabel("feed flow $w_1$ (l/s)")
        axg.legend(loc="upper right", fontsize=8)
        fig.tight_layout()
        return fig


@dataclass(kw_only=True, eq=False)
class RunResult:
    """Everything a run produced (before it is written to disk).

    Attributes
    ----------
    config : RunConfig
    metadata : dict
        Versions, git commit, host, timings.
    steady_state_map : SteadyStateMap
    data, train, validation, test : IODataset
        The identification record, its time-ordered split, and the test record.
    best_train, best_validation : IODataset
        The record of the best recipe, split in time order.
    control_train, control_validation : IODataset
        The control model's training records (joined) and its held-out record.
    models : dict
        ``{structure: NARXModel}``; ``"paper"`` is the 4-7-1 network, ``"best"`` the best
        recipe of :func:`cstrctl.narx.fit_best_model`, ``"control"`` the NNMPC's model
        of :func:`cstrctl.narx.fit_control_model`.
    identification : dict
        ``{structure: ValidationResult}`` (see :func:`cstrctl.validation.validate_model`).
    sweep : cstrctl.narx.SweepResult or None
        The hidden-size sweep.
    closed_loop : dict
        ``{scenario: {controller: ClosedLoopResult}}``.
    """

    config: RunConfig
    metadata: dict = field(default_factory=dict)
    steady_state_map: SteadyStateMap | None = None
    data: object = None
    train: object = None
    validation: object = None
    test: object = None
    best_train: object = None
    best_validation: object = None
    control_train: object = None
    control_validation: object = None
    models: dict = field(default_factory=dict)
    identification: dict = field(default_factory=dict)
    sweep: object = None
    closed_loop: dict = field(default_factory=dict)

    def summary(self):
        """Tables of the identification errors and of the closed-loop metrics."""
        lines = []
        if self.identification:
            lines.append(f"{'structure':<10}{'record':<12}{'1-step':>9}{'k-step':>9}"
                         f"{'free run':>10}  Billings (test)")
            for name, val in self.identification.items():
                for record in val.datasets:
                    tests = val.correlation[record]
                    lines.append(
                        f"{name:<10}{record:<12}"
                        + "".join(f"{val.statistics(record, kind).nrmse:>9.4f}"
                                  for kind in ("one_step", "k_step"))
                        + f"{val.statistics(record, 'free_run').nrmse:>10.4f}  "
                        + (f"{len(tests) - len(tests.failed)}/{len(tests)} passed"
                           if record == "test" else ""))
            lines.append("")
        if self.closed_loop:
            lines.append(f"{'scenario':<13}{'controller':<11}{'IAE':>9}{'ISE':>9}{'TV(u)':>8}"
                         f"{'overshoot %':>12}{'failed':>7}{'ms/step':>9}")
            for scenario, runs in self.closed_loop.items():
                for name, res in runs.items():
                    m = res.metrics()
                    lines.append(f"{scenario:<13}{name:<11}{m.iae:>9.3f}{m.ise:>9.3f}"
                                 f"{m.tv_u:>8.2f}{m.max_overshoot:>12.2f}{m.n_failed:>7}"
                                 f"{m.solve_ms_median:>9.3f}")
        return "\n".join(lines)

    def plot(self, scenario, controllers=None):
        """Every controller (or the named ones) on one scenario: output, input, level.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from cstrctl import reports

        runs = self.closed_loop[scenario]
        names = tuple(runs) if controllers is None else tuple(controllers)
        return reports.closed_loop_figure(
            scenario, runs, names, "every controller" if controllers is None else
            ", ".join(names), reports.controller_labels(self.config, self.models))


# ----------------------------------------------------------------------- metadata
def run_metadata():
    """Versions of the packages a run depends on, the Python version and the git commit."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    versions = {"python": platform.python_version()}
    for name in ("cstrctl", "numpy", "scipy", "control", "scikit-learn", "cvxpy", "osqp",
                 "matplotlib", "tqdm"):
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = "not installed"
    return {"versions": versions, "git_commit": git_commit(), "platform": platform.platform()}


def git_commit():
    """The commit of the cstrctl source tree (``+dirty`` with local changes), or None."""
    import subprocess

    here = os.path.dirname(os.path.abspath(__file__))
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                                text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=5,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return commit + ("+dirty" if dirty else "") if commit else None


# ------------------------------------------------------------------------- stages
class _Progress:
    """One tqdm bar over the work units of a run (quiet when disabled)."""

    def __init__(self, total, enabled):
        from tqdm.auto import tqdm

        self._bar = tqdm(total=total, disable=not enabled, desc="cstrctl run", unit="step",
                         leave=True, dynamic_ncols=True)

    def stage(self, text):
        self._bar.set_description(text, refresh=True)

    def advance(self, n=1):
        self._bar.update(n)

    def close(self):
        self._bar.close()


def _n_units(config):
    return 1 + 4 + 1 + len(config.scenarios.names) * len(CONTROLLERS) + 1


def _data_params(config):
    """IdentificationConfig settings shared by every record of a run."""
    d, p = config.data, config.plant
    return {"dt": d.dt, "excitation": d.excitation, "hold_min": d.hold_min,
            "hold_max": d.hold_max, "noise_std": d.noise_std, "params": p,
            "u_min": p.u_min, "u_max": p.u_max}


def stage_data(result, progress):
    """Identification record (split in time order) and the separate test record."""
    from cstrctl.data import IdentificationConfig, generate_identification_data
    from cstrctl.plant import CSTR

    c, seeds = result.config, result.config.seeds
    progress.stage("steady states, data")
    result.steady_state_map = SteadyStateMap.from_plant(CSTR(c.plant))
    common = _data_params(c)
    result.data = generate_identification_data(IdentificationConfig(
        n_samples=c.data.n_samples, seed=seeds.data, **common))
    result.train, result.validation = result.data.split(c.data.validation_fraction)
    result.test = generate_identification_data(IdentificationConfig(
        n_samples=c.data.test_n_samples, seed=seeds.test_data, **common))
    progress.advance()


def _common_params(config):
    """NARXModel parameters every network of a run shares."""
    net, tr = config.network, config.training
    return {"input_delay": net.input_delay, "activation": net.activation, "alpha": tr.alpha,
            "init_max_iter": tr.sklearn_max_iter, "max_nfev": tr.lm_max_iter}


def stage_identification(result, progress):
    """Fit the paper's 4-7-1 network, sweep the hidden size, fit the best recipe.

    Uses :func:`cstrctl.narx.fit_paper_model`, :func:`cstrctl.narx.hidden_size_sweep`
    and :func:`cstrctl.narx.fit_best_model` with the run's settings.
    """
    import itertools

    from cstrctl import narx
    from cstrctl.data import IdentificationConfig, generate_identification_data

    c = result.config
    net, tr, seed = c.network, c.training, c.seeds.training
    common = _common_params(c)
    progress.stage("NARX: paper network")
    result.models["paper"] = _quiet(
        narx.fit_paper_model, result.train, random_state=seed, hidden_layer_size=net.n_hidden,
        n_output_lags=net.n_output_lags, n_input_lags=net.n_input_lags, **common)
    progress.advance()
    progress.stage("NARX: hidden-size sweep")
    result.sweep = _quiet(
        narx.hidden_size_sweep, result.train, result.validation,
        hidden_sizes=net.sweep_hidden,
        lag_orders=tuple(itertools.product(net.sweep_output_lags, net.sweep_input_lags)),
        k=c.validation.k_step, criterion=tr.sweep_criterion, random_state=seed, **common)
    progress.advance()
    progress.stage("NARX: best recipe")
    record = generate_identification_data(IdentificationConfig(
        n_samples=c.data.best_n_samples, seed=c.seeds.best_data, **_data_params(c)))
    result.best_train, result.best_validation = record.split(c.data.validation_fraction)
    result.models["best"] = _quiet(
        narx.fit_best_model, result.best_train, random_state=seed,
        hidden_layer_size=net.best_n_hidden, n_output_lags=net.best_n_output_lags,
        n_input_lags=net.best_n_input_lags, sample_time_multiple=net.best_sample_time_multiple,
        loss=net.best_loss, horizon=tr.horizon, window_stride=tr.window_stride,
        multistep_max_nfev=tr.multistep_max_iter, **{**common, "max_nfev": tr.best_lm_max_iter})
    progress.advance()
    progress.stage("NARX: control model")
    result.control_train, result.control_validation = control_records(c, result.data)
    result.models["control"] = _quiet(narx.fit_control_model, result.control_train,
                                      random_state=seed)
    progress.advance()


def _quiet(function, *args, **kwargs):
    """Call a fitting function without ConvergenceWarnings on the console."""
    import warnings

    from sklearn.exceptions import ConvergenceWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        return function(*args, **kwargs)


def stage_validation(result, progress):
    """One-step, k-step and free-run predictions and the correlation tests, every record.

    Each model is validated on its own training and validation blocks and on the common
    test record (resampled to the model's sample time when it is coarser).
    """
    from cstrctl.validation import validate_model

    progress.stage("validation")
    v = result.config.validation
    own = {"paper": (result.train, result.validation),
           "best": (result.best_train, result.best_validation),
           "control": (result.control_train, result.control_validation)}
    for name, model in result.models.items():
        train, validation = own[name]
        records = {"training": train, "validation": validation, "test": result.test}
        result.identification[name] = validate_model(model, records, k=v.k_step,
                                                     max_lag=v.max_lag)
    progress.advance()


def control_records(config, data):
    """Training records of the control model and its held-out validation record.

    Training: the run's identification record `data` (an IODataset, before its split)
    and a long-hold record (:data:`cstrctl.narx.CONTROL_DATA`: holds up to 100 s, so the
    level settles at small and large inputs); validation: another long-hold record, a
    fifth as long.
    """
    from cstrctl import narx
    from cstrctl.data import IdentificationConfig, generate_identification_data

    d, s = config.data, config.seeds
    shared = _data_params(config)
    long_hold = {**shared, "hold_max": narx.CONTROL_DATA[1]["hold_max"]}

    def record(**fields):
        return generate_identification_data(IdentificationConfig(**fields))

    train = [data, record(**long_hold, n_samples=d.control_n_samples, seed=s.control_data)]
    validation = record(**long_hold, n_samples=d.control_n_samples // 5,
                        seed=s.control_data + 1)
    return narx.concatenate_records(train), validation


def make_controllers(config, plant, models):
    """The controllers of a run, by name (fresh objects; ``reset`` happens in the loop)."""
    from cstrctl.controllers import OpenLoop, PIController
    from cstrctl.controllers.lmpc import LinearMPC, LinearMPCConfig
    from cstrctl.controllers.nmpc import IdealNMPC, NMPCConfig
    from cstrctl.controllers.nnmpc import NNMPC, NNMPCConfig

    c = config.controller
    p = config.plant
    mpc = dict(N1=c.N1, N2=c.N2, Nu=c.Nu, rho=c.rho, u_min=p.u_min, u_max=p.u_max,
               dt=config.data.dt)
    nnmpc_model = models.get(c.nnmpc_model)
    return {
        "nnmpc": lambda: NNMPC(nnmpc_model, NNMPCConfig(
            method=c.method, bias_correction=c.bias_correction, **mpc)),
        "lmpc": lambda: LinearMPC(plant, LinearMPCConfig(
            operating_input=c.lmpc_operating_input, **mpc)),
        "pi": lambda: PIController.simc(plant, w1=c.lmpc_operating_input, tau_c=c.pi_tau_c,
                                        dt=config.data.dt),
        "nmpc": lambda: IdealNMPC(plant, NMPCConfig(method=c.method, **mpc)),
        "open-loop": lambda: OpenLoop(dt=config.data.dt, u_min=p.u_min, u_max=p.u_max),
    }


def make_scenarios(config, plant):
    """The configured scenarios, with the run's seed, plant and duration."""
    from cstrctl.simulation import scenario

    out = {}
    dt = config.data.dt
    for name in config.scenarios.names:
        changes = {"seed": config.seeds.scenarios, "dt": dt}
        if config.scenarios.duration > 0:
            changes["n_samples"] = max(round(config.scenarios.duration / dt), 2)
        sc = scenario(name, **changes)
        if config.plant != CSTRParams() and name != "matlab-demo":
            # start at rest on this plant: the steady state of the input applied before
            sc = sc.with_changes(x0=tuple(plant.steady_states(sc.u_prev)[0].x))
        out[name] = sc
    return out


def stage_closed_loop(result, progress):
    """Every controller on every scenario."""
    from cstrctl.plant import CSTR
    from cstrctl.simulation import run_closed_loop

    plant = CSTR(result.config.plant)
    factories = make_controllers(result.config, plant, result.models)
    for name, sc in make_scenarios(result.config, plant).items():
        result.closed_loop[name] = {}
        for controller in CONTROLLERS:
            progress.stage(f"closed loop: {name}, {controller}")
            result.closed_loop[name][controller] = run_closed_loop(
                plant, factories[controller](), sc)
            progress.advance()


#: The stages of a run, in order (the report is written after them).
STAGES = ("stage_data", "stage_identification", "stage_validation", "stage_closed_loop")


# ------------------------------------------------------------------------ outputs
def _finite(value):
    """JSON-safe float: NaN and inf become None."""
    value = float(value)
    return value if math.isfinite(value) else None


def summary_dict(result):
    """The ``summary.json`` content of a run (identification and closed-loop metrics).

    Keys::

        {"identification": {STRUCTURE: {"nrmse_one_step_test", "nrmse_k_step_test",
            "nrmse_free_run_test", ..., "billings": {TEST: {"n_outside", "n_lags",
            "passed"}}}},
         "closed_loop": {SCENARIO: {CONTROLLER: {"iae", "ise", "tv_u", "max_overshoot",
            "u_min", "u_max", "failed_steps", "solve_ms_median", "solve_ms_p95", ...}}},

    ``max_overshoot`` is the largest overshoot in percent of the setpoint step over the
    ``n_steps`` segments whose step exceeds the settling band, 0 when there is none (a
    pure regulation scenario). Undefined values (a settling time that never came) are
    ``null``.
         "config": ..., "metadata": ...}
    """
    ident = {}
    for name, val in result.identification.items():
        entry = {"structure": _structure(result.models[name])}
        for part, record in (("train", "training"), ("validation", "validation"),
                             ("test", "test")):
            for kind in ("one_step", "k_step", "free_run"):
                stats = val.statistics(record, kind)
                entry[f"nrmse_{kind}_{part}"] = _finite(stats.nrmse)
                entry[f"fit_percent_{kind}_{part}"] = _finite(stats.fit_percent)
        entry["k_step"] = val.k
        for key, record in (("billings", "test"), ("billings_training", "training")):
            tests = val.correlation[record]
            entry[key] = {t.name: {"n_outside": t.n_outside, "n_lags": t.n_counted,
                                   "threshold": t.threshold, "p_value": _finite(t.p_value),
                                   "passed": bool(t.passed)} for t in tests}
            entry[f"{key}_passed"] = bool(tests.passed)
        ident[name] = entry
    closed = {}
    for name, runs in result.closed_loop.items():
        closed[name] = {}
        for controller, res in runs.items():
            m = res.metrics()
            closed[name][controller] = {
                "label": res.controller, "iae": _finite(m.iae), "ise": _finite(m.ise),
                "itae": _finite(m.itae), "tv_u": _finite(m.tv_u),
                # percent of the step; a scenario without setpoint steps has none: 0
                "max_overshoot": float(m.max_overshoot) if math.isfinite(m.max_overshoot)
                else 0.0,
                "n_steps": sum(math.isfinite(seg.overshoot) for seg in m.segments),
                "max_settling_time": _finite(m.max_settling_time),
                "max_abs_offset": _finite(m.max_abs_offset),
                "time_on_bound": _finite(m.time_on_bound),
                "u_min": _finite(m.u_min), "u_max": _finite(m.u_max),
                "failed_steps": int(m.n_failed),
                "solve_ms_median": _finite(m.solve_ms_median),
                "solve_ms_p95": _finite(m.solve_ms_p95)}
    out = {"identification": ident, "closed_loop": closed}
    if result.sweep is not None:
        out["hidden_size_sweep"] = result.sweep.to_dict()
    out["config"] = result.config.to_dict()
    out["metadata"] = result.metadata
    return out


def _structure(model):
    """The structure of a NARX model as a dict (lags, hidden units, training loss)."""
    return {"n_output_lags": int(model.n_output_lags), "n_input_lags": int(model.n_input_lags),
            "input_delay": int(model.input_delay),
            "n_hidden": int(model.hidden_layer_size), "loss": str(model.loss),
            "dt": float(model.dt_)}


def build_report(result):
    """The pages of ``report.pdf`` (a :class:`cstrctl.reports.Report`) from a run result."""
    from cstrctl import reports

    return reports.run_report(result)


def execute(config=None, *, progress=False):
    """Run every stage and return the :class:`RunResult`, writing nothing.

    Parameters
    ----------
    config : RunConfig, optional
    progress : bool, default=False
        Show a progress bar.

    Returns
    -------
    RunResult
    """
    config = RunConfig() if config is None else config
    if not isinstance(config, RunConfig):
        raise TypeError(f"`config` must be a RunConfig; got {type(config).__name__}.")
    result = RunResult(config=config, metadata=run_metadata())
    bar = _Progress(_n_units(config), bool(progress))
    try:
        _run_stages(result, bar)
    finally:
        bar.close()
    return result


def _run_stages(result, bar):
    """Every stage of :data:`STAGES` in order, timed into ``result.metadata``."""
    import sys
    import time

    timings = result.metadata.setdefault("timings_s", {})
    module = sys.modules[__name__]  # looked up at call time (tests replace stages)
    for stage in STAGES:
        start = time.perf_counter()
        getattr(module, stage)(result, bar)
        timings[stage.removeprefix("stage_")] = round(time.perf_counter() - start, 3)


def run(config=None, out_dir="reports", *, quick=False, progress=None):
    """Run the whole workflow and write ``report.pdf``, ``summary.json`` and PNG figures.

    Parameters
    ----------
    config : RunConfig, optional
        Defaults when omitted.
    out_dir : str or os.PathLike, default='reports'
        Output folder, created if missing. Files are built in a temporary folder inside it
        and moved into place one by one (``os.replace``) only after every stage succeeded,
        ``report.pdf`` last: an interrupted run leaves no half-written report.
    quick : bool, default=False
        Use :meth:`RunConfig.quick` (smaller data, shorter scenarios).
    progress : bool, optional
        Show a progress bar on stderr; default: only when stderr is a terminal.

    Returns
    -------
    dict
        The summary (as written to ``summary.json``) with ``"files"`` added.
    """
    import json
    import shutil
    import sys
    import tempfile
    import time

    config = RunConfig() if config is None else config
    if not isinstance(config, RunConfig):
        raise TypeError(f"`config` must be a RunConfig; got {type(config).__name__}.")
    if quick:
        config = config.quick()
    if progress is None:
        progress = sys.stderr.isatty()
    out_dir = os.fspath(out_dir)
    os.makedirs(out_dir, exist_ok=True)
    result = RunResult(config=config, metadata={**run_metadata(), "quick": bool(quick)})
    timings = result.metadata.setdefault("timings_s", {})
    bar = _Progress(_n_units(config), bool(progress))
    tmp = tempfile.mkdtemp(prefix=".cstrctl-run-", dir=out_dir)
    try:
        _run_stages(result, bar)
        bar.stage("report")
        start = time.perf_counter()
        report = build_report(result)
        written = report.write(tmp, metadata={"Subject": "cstrctl run"})
        timings["report"] = round(time.perf_counter() - start, 3)
        summary = summary_dict(result)
        summary["report"] = {"n_pages": written["n_pages"], "pages": report.names}
        with open(os.path.join(tmp, "summary.json"), "w") as fh:
            json.dump(summary, fh, indent=2, allow_nan=False)
        bar.advance()
        files = [os.path.basename(p) for p in written["pngs"]] + ["summary.json",
                                                                  "report.pdf"]
        for name in files:
            os.replace(os.path.join(tmp, name), os.path.join(out_dir, name))
    finally:
        bar.close()
        shutil.rmtree(tmp, ignore_errors=True)
    summary["files"] = [os.path.join(out_dir, name) for name in files]
    return summary
