"""The cases of a sweep: the grid crossed with the hypercube, checked before any work.

:func:`design` turns a :class:`~cstrctl.sweep.SweepSpec` into a :class:`Design`: one case
per point, in a fixed order (the grid's first axis slowest, the hypercube's points
innermost), with every input resolved (the scenario's own noise when ``noise_std`` is not
an axis, every mismatch factor, 1 when not varied) and the settings a controller ignores
left empty, so that cases that would run the same closed loop are kept once. Each case
has an index (``case``) and an identity (``case_id``, a hash of its inputs) that
``--resume`` matches. The run configuration of each distinct setting is built (and
dropped: a case keeps only its changes to the base) and the model key of each NNMPC case
computed here, so a bad value stops the sweep before any work (docs/design.md section 9).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from dataclasses import dataclass

from cstrctl import __version__
from cstrctl._constants import CONTROLLERS, MISMATCH_PARAMETERS
from cstrctl._validate import rename_keys
from cstrctl.plant import CSTR
from cstrctl.scenarios import scenario
from cstrctl.sweep.spec import CONFIG_SECTIONS, MAX_CASES, _config_key_type
from cstrctl.workflow import ConfigError
from cstrctl.workflow.stages import operating_inputs

__all__ = ["INPUT_COLUMNS", "Design", "apply_changes", "design", "mismatch_label",
           "model_key"]

#: Input columns of every case, before the run configuration's axes.
INPUT_COLUMNS = ("case", "case_id", "controller", "scenario", "seed", "noise_std",
                 "mismatch", *(f"mismatch.{p}" for p in MISMATCH_PARAMETERS), "model")
#: pandas dtypes of the input columns (config axes: by the key's type).
INPUT_DTYPES = {"case": "int64", "case_id": "string", "controller": "string",
                "scenario": "string", "seed": "int64", "noise_std": "float64",
                "mismatch": "string", **{f"mismatch.{p}": "float64"
                                          for p in MISMATCH_PARAMETERS},
                "model": "string"}
_DTYPE_OF_TYPE = {int: "Int64", float: "float64", bool: "boolean", str: "string"}


def mismatch_label(factors):
    """A short label of mismatch factors: ``"nominal"`` or ``"k1 x0.9, Cb1 x1.1"``.

    Parameters
    ----------
    factors : mapping of str to float
        Factor of each parameter (1 = nominal).

    Returns
    -------
    str
    """
    parts = [f"{p} x{factors[p]:g}" for p in MISMATCH_PARAMETERS if factors.get(p, 1.0) != 1.0]
    return ", ".join(parts) or "nominal"


#: Version of the cache key's contents (2: the control model's fits and check inputs), so
#: that models cached under an older key are fitted again.
_KEY_VERSION = 2


def model_key(config):
    """The cache key of the NNMPC's model of `config`: a hash of what determines it.

    The model's name and parameters, the nominal plant, the records it is trained on
    (``data`` and ``control_data`` or ``best_data``), the validation split, the version of
    cstrctl and, for the control model, ``models.control_fits`` and the inputs its steady
    states are checked on (:func:`cstrctl.workflow.stages.fit_until_at_rest`: they follow
    the base's scenarios).

    Parameters
    ----------
    config : RunConfig

    Returns
    -------
    str
        16 hexadecimal digits.
    """
    d = config.to_dict()
    name = config.models.nnmpc
    records = {"paper": (), "best": ("best_data",), "control": ("control_data",)}[name]
    parts = {"model": name, "params": d["models"][name], "plant": d["plant"],
             "records": {r: d[r] for r in ("data", *records)},
             "validation_fraction": d["validation"]["validation_fraction"],
             "cstrctl": __version__, "key": _KEY_VERSION}
    if name == "control":
        grid = operating_inputs(config, CSTR(config.plant))
        parts["fits"] = d["models"]["control_fits"]
        parts["checked_on"] = None if grid is None else [float(f"{u:.12g}") for u in grid]
    text = json.dumps(parts, sort_keys=True, allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def apply_changes(base, changes):
    """`base` with a case's run configuration axes set (through ``RunConfig.replace``).

    Parameters
    ----------
    base : RunConfig
        The sweep's base configuration.
    changes : tuple of (str, object)
        ``(axis, value)`` pairs, e.g. ``(("mpc.N2", 10), ("nnmpc.method", "trf"))``.

    Returns
    -------
    RunConfig

    Raises
    ------
    ConfigError
        Naming the key, if the configuration rejects a value.
    """
    return base.replace(**_nested(changes)) if changes else base


def _nested(changes):
    """``(("mpc.N2", 10),)`` -> ``{"mpc": {"N2": 10}}``."""
    out = {}
    for axis, value in changes:
        parts = axis.split(".")
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = list(value) if isinstance(value, tuple) else value
    return out


def _cell(value):
    """A table cell: scalars as they are, lists as JSON text."""
    if isinstance(value, tuple | list):
        return json.dumps(_lists(value))
    return value


def _lists(value):
    if isinstance(value, tuple | list):
        return [_lists(v) for v in value]
    return value


@dataclass(frozen=True)
class Design:
    """The cases of a sweep, their run configurations and the models they need.

    Parameters
    ----------
    spec : SweepSpec
        The spec the cases come from.
    cases : tuple of dict
        One dict per case: every input column (:data:`INPUT_COLUMNS` and the config axes).
    base_json : str
        The base run configuration as canonical JSON (what the tasks receive once).
    case_changes : tuple of tuple
        The run configuration axes of each case, ``((axis, value), ...)`` (the ones
        the case's controller uses); :func:`apply_changes` gives its configuration.
    models : dict
        ``{model key: changes}``: one entry per distinct NNMPC model, with the changes
        of a setting that trains it.
    dtypes : dict
        pandas dtype of every input column.
    """

    spec: object
    cases: tuple
    base_json: str
    case_changes: tuple
    models: dict
    dtypes: dict

    @property
    def n_cases(self):
        """Number of cases."""
        return len(self.cases)

    def config_of(self, case):
        """The run configuration of a case.

        Parameters
        ----------
        case : int
            The case's index (``case`` column).

        Returns
        -------
        RunConfig
        """
        return apply_changes(self.spec.base, self.case_changes[case])

    def model_config_json(self, key):
        """The canonical JSON of a run configuration that trains the model `key`.

        Parameters
        ----------
        key : str
            A key of :attr:`models`.

        Returns
        -------
        str
        """
        return json.dumps(apply_changes(self.spec.base, self.models[key]).to_dict(),
                          sort_keys=True)

    @property
    def columns(self):
        """Input columns, in order."""
        return tuple(self.dtypes)

    def factors(self):
        """Axes that take more than one value, in the spec's order (for the report).

        Returns
        -------
        list of str
            Table columns: ``controller`` excluded, ``mismatch`` for a family.
        """
        out = []
        for axis in ("scenario", "seed", *self.spec.axes):
            column = axis
            values = {c[column] for c in self.cases if c[column] is not None}
            if axis != "controller" and len(values) > 1 and column not in out:
                out.append(column)
        return out


def _axes(spec):
    """``[(axis, values)]`` of the grid, with the implicit axes first."""
    grid = dict(spec.grid)
    implicit = [("controller", CONTROLLERS), ("scenario", spec.base.scenarios.names),
                ("seed", (spec.base.scenarios.seed,))]
    return [(a, v) for a, v in implicit if a not in grid] + list(spec.grid)


def _relevant(axis, controller):
    section = axis.split(".")[0]
    return section not in CONFIG_SECTIONS or controller in CONFIG_SECTIONS[section]


def design(spec):
    """The cases of `spec`, every value checked.

    Parameters
    ----------
    spec : SweepSpec

    Returns
    -------
    Design

    Raises
    ------
    ConfigError
        If the design exceeds :data:`~cstrctl.sweep.spec.MAX_CASES` cases, a setting is
        rejected by the run configuration (naming the key and the values of the case),
        or a mismatch makes the simulated plant invalid (naming ``mismatch.<p>``).
    """
    axes = _axes(spec)
    points = spec.lhs.points() if spec.lhs is not None else [{}]
    n_raw = math.prod(len(v) for _, v in axes) * len(points)
    if n_raw > MAX_CASES:
        raise ConfigError(f"the design has {n_raw} cases (the product of the axes' lengths "
                          f"and lhs.n); at most {MAX_CASES} can run in reasonable time.")
    config_axes = spec.config_axes
    key_types = {a: _config_key_type(a) for a in config_axes}
    noise = {}
    seen, cases, case_changes = set(), [], []
    models, checked, plants = {}, {}, {}
    names = [a for a, _ in axes]
    for values in itertools.product(*(v for _, v in axes)):
        for point in points:
            raw = {**dict(zip(names, values, strict=True)), **point}
            case = _case(raw, config_axes, key_types, noise)
            identity = json.dumps({k: _lists(v) for k, v in case.items()}, sort_keys=True)
            if identity in seen:
                continue
            seen.add(identity)
            changes = tuple((a, case[a]) for a in config_axes if case[a] is not None)
            if changes not in checked:  # each setting checked once; its config not kept
                checked[changes] = model_key(_config(spec.base, changes))
            factors = tuple(case[f"mismatch.{p}"] for p in MISMATCH_PARAMETERS)
            if factors not in plants:
                plants[factors] = _check_plant(spec.base, factors)
            if case["controller"] == "nnmpc":
                case["model"] = checked[changes]
                models.setdefault(case["model"], changes)
            case["case_id"] = hashlib.sha256(identity.encode()).hexdigest()[:16]
            case["case"] = len(cases)
            cases.append({c: _cell(case.get(c)) for c in (*INPUT_COLUMNS, *config_axes)})
            case_changes.append(changes)
    dtypes = {**INPUT_DTYPES,
              **{a: _DTYPE_OF_TYPE.get(key_types[a], "string") for a in config_axes}}
    base_json = json.dumps(spec.base.to_dict(), sort_keys=True)
    return Design(spec=spec, cases=tuple(cases), base_json=base_json,
                  case_changes=tuple(case_changes), models=models, dtypes=dtypes)


def _case(raw, config_axes, key_types, noise):
    """The inputs of one case: factors resolved, noise resolved, ignored settings None."""
    controller = raw["controller"]
    factors = {p: 1.0 for p in MISMATCH_PARAMETERS}
    factors.update(dict(raw.get("mismatch", ())))
    for p in MISMATCH_PARAMETERS:
        factors[p] = float(raw.get(f"mismatch.{p}", factors[p]))
    name = raw["scenario"]
    if "noise_std" in raw:
        sigma = float(raw["noise_std"])
    else:
        if name not in noise:
            noise[name] = scenario(name).noise_std
        sigma = noise[name]
    case = {"controller": controller, "scenario": name, "seed": int(raw["seed"]),
            "noise_std": sigma, "mismatch": mismatch_label(factors),
            **{f"mismatch.{p}": factors[p] for p in MISMATCH_PARAMETERS}, "model": None}
    for axis in config_axes:
        value = raw[axis] if _relevant(axis, controller) else None
        if key_types[axis] is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)  # TOML's 1 for 1.0; anything else is checked by the config
        case[axis] = value
    return case


def _config(base, changes):
    """The run configuration of one setting, checked."""
    try:
        return apply_changes(base, changes)
    except ConfigError as exc:
        values = ", ".join(f"{a} = {_lists(v)!r}" for a, v in changes)
        raise ConfigError(f"the case with {values}: {exc}") from exc


def _check_plant(base, factors):
    """The simulated plant's parameters of one mismatch, checked."""
    p = base.plant
    scaled = {name: getattr(p, name) * f
              for name, f in zip(MISMATCH_PARAMETERS, factors, strict=True) if f != 1.0}
    try:
        return dataclasses.replace(p, **scaled)
    except (TypeError, ValueError) as exc:
        message = rename_keys(str(exc), {name: f"mismatch.{name}"
                                         for name in MISMATCH_PARAMETERS})
        label = mismatch_label(dict(zip(MISMATCH_PARAMETERS, factors, strict=True)))
        raise ConfigError(f"the simulated plant of the mismatch ({label}) is not a valid "
                          f"plant: {message}") from exc
