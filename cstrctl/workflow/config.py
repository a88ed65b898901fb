"""The configuration of a run: :class:`RunConfig`, composed of the library's own configs.

Each section of the TOML file builds one object that checks its own values: ``[plant]``
a :class:`~cstrctl.CSTRParams`; ``[data]``, ``[test_data]``, ``[best_data]`` and
``[control_data]`` one :class:`~cstrctl.data.IdentificationConfig` per record;
``[models.paper]``, ``[models.best]``, ``[models.control]`` the keyword parameters of each
:class:`~cstrctl.narx.NARXModel`; ``[mpc]``, ``[nnmpc]``, ``[nmpc]``, ``[lmpc]`` the
controllers' configs (:class:`~cstrctl.controllers.MPCConfig` and its subclasses);
``[sweep]``, ``[validation]``, ``[pi]``, ``[scenarios]`` the settings of
:mod:`cstrctl.workflow.settings`. Later sections build on earlier ones: the records take
what ``[data]`` sets besides their own length and seed, and every MPC what ``[mpc]``
sets; the run itself sets the plant of every record, the sample time of every record and
controller (``data.dt``) and the controllers' input bounds (the plant's).
"""

from __future__ import annotations

import dataclasses
import os
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field

from cstrctl._constants import MODEL_PRESETS
from cstrctl._validate import rename_keys
from cstrctl.controllers import LinearMPCConfig, MPCConfig, NMPCConfig, NNMPCConfig
from cstrctl.data import IdentificationConfig
from cstrctl.narx import BEST_DATA, CONTROL_DATA, NARXModel
from cstrctl.plant import CSTR, CSTRParams
from cstrctl.simulation import Scenario
from cstrctl.validation import min_residuals
from cstrctl.workflow._toml import (
    ConfigError,
    Section,
    build,
    dataclass_keys,
    plain,
    read_toml,
    value_keys,
    values_of,
)
from cstrctl.workflow.settings import (
    NARX_DEFAULTS,
    NOISY_TEST_STREAM,
    SWEEP_MODEL_PARAMS,
    Models,
    NARXParams,
    PISettings,
    ScenarioSettings,
    SweepSettings,
    ValidationSettings,
    _thaw,
)

__all__ = ["SECTIONS", "ConfigError", "RunConfig", "load_config"]

#: What makes a record itself: never taken from ``[data]``.
_RECORD_OWN = ("n_samples", "seed")
_RECORD_KEYS = dataclass_keys(IdentificationConfig, exclude=("params",))
#: The records of a run after the training record, with their own defaults.
_RECORDS = {"test_data": {"n_samples": 10_000, "seed": 1},
            "best_data": dict(BEST_DATA),
            "control_data": dict(CONTROL_DATA[1])}
_MPC_FIXED = {"u_min": "plant.u_min", "u_max": "plant.u_max", "dt": "data.dt"}


def _data_base(built):
    p = built["plant"]
    return {"params": p, "u_min": p.u_min, "u_max": p.u_max}


def _record_section(own):
    def base(built):
        data = built["data"]
        inherited = {key: getattr(data, key) for key in _RECORD_KEYS if key not in _RECORD_OWN}
        return {**inherited, "params": data.params, **own}

    return Section(make=IdentificationConfig, base=base,
                   keys={k: t for k, t in _RECORD_KEYS.items() if k != "dt"},
                   fixed={"params": "plant", "dt": "data.dt"})


def _unset_empty(params):
    """NARXModel parameters with TOML's empty array as None where None is the default
    (TOML has no null: ``focus_region = []`` removes a preset's focus region)."""
    return {k: None if v == () and NARX_DEFAULTS[k] is None else v for k, v in params.items()}


def _narx_section(preset, exclude=()):
    # the key types are the model's defaults', so that a preset's memory (None by
    # default: any value, the model checks it) can be replaced by another or removed
    preset = dict(preset)
    return Section(make=lambda **params: NARXParams(_unset_empty(params)),
                   base=lambda built: preset,
                   keys=value_keys(NARX_DEFAULTS, exclude=exclude),
                   values=lambda obj: obj.params)


def _mpc_section(cls, base):
    return Section(make=cls, keys=dataclass_keys(cls, exclude=tuple(_MPC_FIXED)), base=base,
                   fixed=_MPC_FIXED)


def _mpc_base(built):
    p = built["plant"]
    return {"u_min": p.u_min, "u_max": p.u_max, "dt": built["data"].dt}


def _inherit_mpc(built):
    return dataclasses.asdict(built["mpc"])


_MODELS = Models()

#: The sections of the TOML file, in the order they are built (later ones read earlier
#: ones), each mapped onto the object that checks it.
SECTIONS = {
    "plant": Section(make=CSTRParams, keys=dataclass_keys(CSTRParams)),
    "data": Section(make=IdentificationConfig, keys=_RECORD_KEYS, base=_data_base,
                    fixed={"params": "plant"}),
    **{name: _record_section(own) for name, own in _RECORDS.items()},
    "validation": Section(make=ValidationSettings, keys=dataclass_keys(ValidationSettings)),
    "models": Section(make=Models, keys=dataclass_keys(Models, exclude=MODEL_PRESETS),
                      children={name: _narx_section(getattr(_MODELS, name).params)
                                for name in ("paper", "best", "control")}),
    "sweep": Section(make=SweepSettings, keys=dataclass_keys(SweepSettings, exclude=("model",)),
                     base=lambda built: {"k": built["validation"].k},
                     children={"model": _narx_section(
                         SWEEP_MODEL_PARAMS, exclude=("n_output_lags", "n_input_lags",
                                                      "hidden_layer_size", "random_state"))}),
    "mpc": _mpc_section(MPCConfig, _mpc_base),
    "nnmpc": _mpc_section(NNMPCConfig, _inherit_mpc),
    "nmpc": _mpc_section(NMPCConfig, _inherit_mpc),
    "lmpc": _mpc_section(LinearMPCConfig, _inherit_mpc),
    "pi": Section(make=PISettings, keys=dataclass_keys(PISettings)),
    "scenarios": Section(make=ScenarioSettings, keys=dataclass_keys(ScenarioSettings),
                         values=lambda obj: {**{key: getattr(obj, key)
                                                for key in dataclass_keys(ScenarioSettings)},
                                             "mismatch": [dict(m) for m in obj.mismatch],
                                             "custom": [_thaw(c) for c in obj.custom]}),
}


def _max_lag(params):
    """Initial samples a model with these (resolved) NARXModel parameters needs."""
    return NARXModel(**params).n_initial_samples


def _no_reference(n_samples, dt, rng=None):  # pragma: no cover - never drawn
    raise AssertionError("only used to check a scenario length")


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything a ``cstrctl run`` depends on, one library object per section.

    Build it from TOML with :func:`load_config`, from nested mappings with
    :meth:`from_dict`, or change a copy with :meth:`replace`; all three go through
    :data:`SECTIONS`, so a section inherits what its base section sets. Created
    directly, the sections must agree with each other where the run sets a value
    (every record's plant and sample time, the controllers' bounds and sample time).

    Parameters
    ----------
    plant : CSTRParams
        The plant of every record, controller and scenario.
    data : IdentificationConfig
        The training record (8000 samples, seed 0); its last
        ``validation.validation_fraction`` is the validation block. Its settings besides
        ``n_samples`` and ``seed`` are the defaults of the other records.
    test_data : IdentificationConfig
        The common test record (10000 samples, seed 1).
    best_data : IdentificationConfig
        The best recipe's record (:data:`cstrctl.narx.BEST_DATA`: 100000 samples, seed 2).
    control_data : IdentificationConfig
        The control model's long-hold record (:data:`cstrctl.narx.CONTROL_DATA`: 50000
        samples, seed 10, holds up to 100 s); its validation record is a fifth as long,
        with the next seed.
    validation : ValidationSettings
        Validation of every model and the records' split.
    models : Models
        The NARX models (paper, best, control) and the NNMPC's choice.
    sweep : SweepSettings
        The hidden-size sweep.
    mpc : MPCConfig
        Horizons and weights shared by the three MPCs (their defaults).
    nnmpc : NNMPCConfig
        The NNMPC.
    nmpc : NMPCConfig
        The ideal NMPC.
    lmpc : LinearMPCConfig
        The linearised MPC.
    pi : PISettings
        The SIMC-tuned PI controller.
    scenarios : ScenarioSettings
        The closed-loop scenarios.

    Raises
    ------
    ConfigError
        If a section has the wrong type, disagrees with the run where the run sets a
        value, a record is too short to validate its model, or the NNMPC's model does not
        fit the controller.

    Examples
    --------
    >>> config = RunConfig.from_dict({"mpc": {"N2": 10, "rho": 0.1}})
    >>> config.nnmpc.N2, config.lmpc.N2, config.nnmpc.Nu
    (10, 10, 2)
    >>> RunConfig.from_dict({"mpc": {"N2": 1}})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    cstrctl.workflow.ConfigError: `mpc.Nu` must be <= `mpc.N2`; got Nu=2, N2=1.
    """

    plant: CSTRParams = field(default_factory=CSTRParams)
    data: IdentificationConfig = field(default_factory=IdentificationConfig)
    test_data: IdentificationConfig = field(
        default_factory=lambda: IdentificationConfig(**_RECORDS["test_data"]))
    best_data: IdentificationConfig = field(
        default_factory=lambda: IdentificationConfig(**_RECORDS["best_data"]))
    control_data: IdentificationConfig = field(
        default_factory=lambda: IdentificationConfig(**_RECORDS["control_data"]))
    validation: ValidationSettings = field(default_factory=ValidationSettings)
    models: Models = field(default_factory=Models)
    sweep: SweepSettings = field(default_factory=SweepSettings)
    mpc: MPCConfig = field(default_factory=MPCConfig)
    nnmpc: NNMPCConfig = field(default_factory=NNMPCConfig)
    nmpc: NMPCConfig = field(default_factory=NMPCConfig)
    lmpc: LinearMPCConfig = field(default_factory=LinearMPCConfig)
    pi: PISettings = field(default_factory=PISettings)
    scenarios: ScenarioSettings = field(default_factory=ScenarioSettings)

    def __post_init__(self):
        hints = typing.get_type_hints(type(self))
        built = {}
        for name, section in SECTIONS.items():
            value = getattr(self, name)
            if not isinstance(value, hints[name]):
                raise ConfigError(f"`{name}` must be a {hints[name].__name__}; got "
                                  f"{type(value).__name__}.")
            if section.fixed:
                expected = section.base(built)
                for key, source in section.fixed.items():
                    if getattr(value, key) != expected[key]:
                        raise ConfigError(
                            f"`{name}.{key}` must be the run's `{source}` (the run sets it; "
                            f"use RunConfig.replace or from_dict); got "
                            f"{getattr(value, key)!r}, expected {expected[key]!r}.")
            built[name] = value
        self._check_record_lengths()
        self._check_nnmpc_model()
        self._check_scenario_length()

    def _check_record_lengths(self):
        """Every record must be long enough for the validation of the model it tests."""
        v = self.validation
        need_corr = min_residuals(v.max_lag)
        records = {"paper": ("data", "test_data"), "best": ("best_data", "test_data"),
                   "control": ("control_data", "test_data")}
        for name, keys in records.items():
            params = getattr(self.models, name).resolved()
            multiple, max_lag = params["sample_time_multiple"], _max_lag(params)
            for key in keys:
                n = getattr(self, key).n_samples
                if key == "test_data":
                    blocks = [n]
                elif key == "control_data":
                    blocks = [n // 5]  # its held-out validation record
                else:
                    f = v.validation_fraction
                    blocks = [round(n * (1 - f)), round(n * f)]
                shortest = min(blocks) // multiple
                need = max_lag + max(need_corr, v.k)
                if shortest < need:
                    raise ConfigError(
                        f"`{key}.n_samples` = {n} is too short to validate the {name} model: "
                        f"its shortest block has {shortest} samples at the model's sample "
                        f"time ({multiple} x data.dt), and max_lag_ {max_lag} plus "
                        f"{max(need_corr, v.k)} residual samples (the correlation tests' "
                        f"{need_corr} for validation.max_lag = {v.max_lag}, or validation.k "
                        f"= {v.k}) need {need}.")

    def _check_nnmpc_model(self):
        """The NNMPC's model must run at the controller's sample time, with its lags."""
        name = self.models.nnmpc
        params = getattr(self.models, name).resolved()
        if params["sample_time_multiple"] != 1:
            raise ConfigError(
                f"`models.nnmpc` = {name!r} needs `models.{name}.sample_time_multiple` = 1 "
                f"(the NNMPC runs at the data's sample time); got "
                f"sample_time_multiple={params['sample_time_multiple']}.")
        for key in ("n_output_lags", "n_input_lags", "input_delay"):
            wanted = getattr(self.nnmpc, key)
            if wanted is not None and wanted != params[key]:
                raise ConfigError(f"`nnmpc.{key}` = {wanted} differs from "
                                  f"`models.{name}.{key}` = {params[key]}: the NNMPC checks "
                                  f"its model's lags.")

    def _check_scenario_length(self):
        """A scenario length the closed-loop runner accepts (checked without drawing it),
        and mismatch and custom scenarios that can be built on this plant."""
        n = self.scenarios.n_samples(self.data.dt)
        if n is not None:
            try:
                Scenario(name="check", n_samples=n, x0=(1.0, 1.0), reference=_no_reference)
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"`scenarios.duration` = {self.scenarios.duration} s at "
                                  f"`data.dt` = {self.data.dt} s gives {n} samples: {exc}"
                                  ) from exc
        try:
            self.scenarios.mismatch_scenarios(CSTR(self.plant), self.data.dt)
        except (TypeError, ValueError) as exc:
            raise ConfigError(rename_keys(str(exc), {"mismatch": "scenarios.mismatch"})
                              ) from exc
        try:
            self.scenarios.custom_scenarios(CSTR(self.plant), self.data.dt)
        except (TypeError, ValueError) as exc:
            raise ConfigError(rename_keys(str(exc), {"custom": "scenarios.custom"})) from exc

    # ----------------------------------------------------------------- building
    @classmethod
    def from_dict(cls, mapping):
        """Build from nested mappings (the parsed TOML); unknown keys are errors.

        Parameters
        ----------
        mapping : dict
            ``{section: {key: value}}`` with the sections of :data:`SECTIONS`; anything
            left out keeps its default.

        Returns
        -------
        RunConfig

        Raises
        ------
        ConfigError
            Naming the key: unknown sections or keys, keys the run sets, wrong types,
            bad values.
        """
        if not isinstance(mapping, Mapping):
            raise ConfigError(f"a configuration must be a table of sections; got "
                              f"{type(mapping).__name__}.")
        unknown = [name for name in mapping if name not in SECTIONS]
        if unknown:
            raise ConfigError(f"unknown configuration section `{unknown[0]}`; known "
                              f"sections: {', '.join(SECTIONS)}.")
        built = {}
        for name, section in SECTIONS.items():
            built[name] = build(section, name, mapping.get(name, {}), built)
        return cls(**built)

    def to_dict(self):
        """Every settable value, as nested JSON-friendly dicts (tuples as lists).

        ``RunConfig.from_dict(config.to_dict()) == config``.

        Returns
        -------
        dict
        """
        return {name: plain(values_of(section, getattr(self, name)))
                for name, section in SECTIONS.items()}

    def _changes(self):
        """The values that differ from what each section gets when nothing is set."""
        out, built = {}, {}
        for name, section in SECTIONS.items():
            obj = getattr(self, name)
            out[name] = _diff(section, obj, built)
            built[name] = obj
        return out

    def replace(self, **sections):
        """A copy with sections changed: ``section={key: value}`` or a whole object.

        Changes go through :data:`SECTIONS` as a TOML file would, so a change of
        ``plant`` reaches every record and controller, and one of ``data`` or ``mpc``
        the sections that inherit it.

        Parameters
        ----------
        **sections
            A mapping of keys to change (nested for ``models`` and ``sweep``), or an
            object of the section's class replacing it whole.

        Returns
        -------
        RunConfig

        Raises
        ------
        ConfigError
            As :meth:`from_dict`; also if a whole object disagrees with the run where the
            run sets a value.

        Examples
        --------
        >>> c = RunConfig().replace(mpc={"N2": 10}, models={"paper": {"hidden_layer_size": 5}})
        >>> c.nnmpc.N2, c.models.paper.params["hidden_layer_size"]
        (10, 5)
        """
        unknown = [name for name in sections if name not in SECTIONS]
        if unknown:
            raise ConfigError(f"unknown configuration section `{unknown[0]}`; known "
                              f"sections: {', '.join(SECTIONS)}.")
        table = self._changes()
        for name, value in sections.items():
            if isinstance(value, Mapping):
                table[name] = _merge(table[name], value)
            else:
                table[name] = values_of(SECTIONS[name], value)
        new = type(self).from_dict(table)
        for name, value in sections.items():
            if not isinstance(value, Mapping) and getattr(new, name) != value:
                raise ConfigError(f"`{name}` differs from the run where the run sets a value "
                                  f"({', '.join(SECTIONS[name].fixed)}): change those in "
                                  f"their own sections.")
        return new

    def quick(self):
        """The ``--quick`` variant: small enough to run in under a minute on two cores.

        Changes (documented in the README): 3000 training samples, a 5000-sample test
        record, 20000 samples for the best recipe, 25 000 long-hold samples for the
        control model, the sweep reduced to hidden sizes 3 and 7, fewer training
        iterations for the paper network, the sweep and the best recipe (initial fit 100,
        LM 50, best recipe's LM 100), every scenario cut to 40 s.

        Returns
        -------
        RunConfig
        """
        fewer = {"init_max_iter": 100, "max_nfev": 50}
        return self.replace(
            data={"n_samples": 3000}, test_data={"n_samples": 5000},
            best_data={"n_samples": 20_000}, control_data={"n_samples": 25_000},
            models={"paper": fewer, "best": {"init_max_iter": 100, "max_nfev": 100,
                                             "multistep_max_nfev": 30}},
            sweep={"hidden_sizes": (3, 7), "lag_orders": ((2, 2),), "model": fewer},
            scenarios={"duration": 40.0})

    def seeds(self):
        """Every seed of the run, by where it is set.

        Returns
        -------
        dict
            ``{"data.seed": 0, ..., "models.paper.random_state": 0, ...}``.
        """
        out = {f"{name}.seed": getattr(self, name).seed
               for name in ("data", *_RECORDS)}
        for name in ("paper", "best", "control"):
            out[f"models.{name}.random_state"] = \
                getattr(self.models, name).params.get("random_state")
        out["sweep.random_state"] = self.sweep.random_state
        out["scenarios.seed"] = self.scenarios.seed
        if self.validation.noise_std > 0:
            out[f"noisy test record: test_data.seed, stream {NOISY_TEST_STREAM}"] = \
                self.test_data.seed
        return out


def _merge(base, changes):
    """`base` updated by `changes`, nested mappings merged key by key."""
    out = dict(base)
    for key, value in changes.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _diff(section, obj, built):
    """The values of `obj` that differ from the section built with nothing set."""
    values = values_of(section, obj)
    try:
        ref = values_of(section, build(section, "", {}, built))
    except ConfigError:  # nothing set is not valid here: keep everything
        return values
    out = {}
    for key, value in values.items():
        if key in section.children:
            changed = _diff(section.children[key], getattr(obj, key), built)
            if changed:
                out[key] = changed
        elif key not in ref or ref[key] != value:
            out[key] = value
    return out


def load_config(path=None):
    """Read a :class:`RunConfig` from a TOML file (defaults for everything not given).

    Parameters
    ----------
    path : str or os.PathLike, optional
        UTF-8 TOML file with optional tables named as :data:`SECTIONS` (``[plant]``,
        ``[data]``, ``[models.paper]``, ``[mpc]``, ...). None gives the defaults.

    Returns
    -------
    RunConfig

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ConfigError
        If the file is not UTF-8 or not valid TOML, or a key is unknown or a value is bad
        (the message names the file and the key).
    """
    if path is None:
        return RunConfig()
    path = os.fspath(path)
    mapping = read_toml(path)
    try:
        return RunConfig.from_dict(mapping)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
