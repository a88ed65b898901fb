"""The spec of a robustness sweep: a base run configuration and the axes varied around it.

A spec is a TOML file (or the same nested mapping) with four tables, each optional:

- ``[sweep]``: ``name`` (the report's title) and ``base``, a run configuration file
  (``cstrctl run --config``), relative to the spec's folder;
- ``[base]``: run configuration tables (``[base.mpc]``, ``[base.scenarios]``, ...), applied
  on top of the ``base`` file as :meth:`~cstrctl.workflow.RunConfig.replace` applies them;
- ``[grid]``: axes, each a list of values, crossed in full (the first axis varies slowest);
- ``[lhs]``: a seeded Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`) of ``n``
  points over ``[low, high]`` ranges of continuous axes, crossed with the grid.

The axes (:data:`CASE_AXES`, ``mismatch.<p>`` and the run configuration's own keys):
``controller`` and ``scenario`` (names; default every controller and the base's
scenarios), ``seed`` (the scenario's seed: reference and noise; default the base's),
``noise_std`` (measurement noise sigma, mol/l; default each scenario's own),
``mismatch`` (a list of tables of factors, a family of plants: ``[{}, {k1 = 0.9}, ...]``),
``mismatch.k1`` ... ``mismatch.w2`` (one factor each, on the SIMULATED plant; the
controllers and the model stay nominal), and any key of the run configuration's sections
:data:`CONFIG_SECTIONS` written as ``section.key`` (``mpc.N2``, ``nnmpc.bias_correction``,
``models.control.hidden_layer_size``, ``control_data.n_samples``...): controller settings
and the identification settings of the control model. Every value is checked here, by
the run configuration's own checks, before any case runs (docs/design.md section 9).
"""

from __future__ import annotations

import hashlib
import json
import math
import numbers
import os
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.stats import qmc

from cstrctl._constants import CONTROLLERS, MISMATCH_PARAMETERS, SCENARIOS
from cstrctl._validate import check_int, rename_keys
from cstrctl.workflow import SECTIONS, ConfigError, RunConfig, load_config, read_toml

__all__ = ["CASE_AXES", "CONFIG_SECTIONS", "MAX_CASES", "LatinHypercubeSpec", "SweepSpec",
           "load_spec"]

#: The tables of a spec file.
SPEC_TABLES = ("sweep", "base", "grid", "lhs")
#: Keys of ``[sweep]``.
_SWEEP_KEYS = ("name", "base")
#: Axes of a case besides the factors and the run configuration's keys.
CASE_AXES = ("controller", "scenario", "seed", "noise_std", "mismatch")
#: Sections of the run configuration whose keys may be axes, with the controllers they
#: change (the others ignore the axis: their cases are run once, the value left empty).
#: The records and models change the NNMPC through its prediction model.
CONFIG_SECTIONS = {
    "mpc": ("nnmpc", "lmpc", "nmpc"),
    "nnmpc": ("nnmpc",),
    "nmpc": ("nmpc",),
    "lmpc": ("lmpc",),
    "pi": ("pi",),
    "models": ("nnmpc",),
    "data": ("nnmpc",),
    "control_data": ("nnmpc",),
    "best_data": ("nnmpc",),
}
#: Most cases one spec may hold (each is a closed loop: about 0.1-2 s of one core).
MAX_CASES = 1_000_000
#: Most points of a Latin hypercube.
MAX_LHS_POINTS = 100_000


def _fail(key, expected, got):
    raise ConfigError(f"`{key}` must be {expected}; got {got!r}.")


def _flatten(table, prefix):
    """``{"mpc": {"N2": [...]}}`` -> ``{"mpc.N2": [...]}`` (TOML dotted keys, either way)."""
    out = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def _config_key_type(axis):
    """The TOML type of a run configuration key ``section[.child].key``, or an error."""
    parts = axis.split(".")
    if parts[0] not in CONFIG_SECTIONS:
        known = (*CASE_AXES, *(f"mismatch.{p}" for p in MISMATCH_PARAMETERS),
                 *(f"{s}.KEY" for s in CONFIG_SECTIONS))
        raise ConfigError(f"unknown axis `{axis}`; known axes: {', '.join(known)} (KEY a key "
                          f"of that section of the run configuration).")
    section = SECTIONS[parts[0]]
    for i, part in enumerate(parts[1:-1], start=1):
        if part not in section.children:
            raise ConfigError(f"unknown axis `{axis}`: [{'.'.join(parts[:i])}] has no table "
                              f"`{part}`; its tables: {', '.join(section.children) or 'none'}.")
        section = section.children[part]
    key = parts[-1] if len(parts) > 1 else ""
    if key in section.fixed:
        raise ConfigError(f"`{axis}` cannot be an axis: the run takes it from "
                          f"`{section.fixed[key]}`.")
    if key not in section.keys:
        raise ConfigError(f"unknown axis `{axis}`; known keys of [{'.'.join(parts[:-1])}]: "
                          f"{', '.join(section.keys)}.")
    return section.keys[key]


def _check_factor(key, value):
    if isinstance(value, bool) or not isinstance(value, numbers.Real) \
            or not math.isfinite(value) or value <= 0:
        _fail(key, "a finite factor > 0", value)
    return float(value)


def _check_family(key, value):
    """A list of mismatch tables -> tuple of sorted ``((name, factor), ...)``."""
    if not isinstance(value, Mapping):
        _fail(key, f"a table of factors on {', '.join(MISMATCH_PARAMETERS)}", value)
    for name in value:
        if name not in MISMATCH_PARAMETERS:
            raise ConfigError(f"unknown mismatch parameter `{key}.{name}`; known: "
                              f"{', '.join(MISMATCH_PARAMETERS)}.")
    return tuple(sorted((name, _check_factor(f"{key}.{name}", f)) for name, f in value.items()))


def _check_value(axis, value):
    """One value of an axis, checked and made hashable (config keys: checked later)."""
    if axis == "controller":
        if value not in CONTROLLERS:
            _fail(axis, f"one of {CONTROLLERS}", value)
        return value
    if axis == "scenario":
        if value not in SCENARIOS:
            _fail(axis, f"one of {SCENARIOS}", value)
        return value
    if axis == "seed":
        try:
            return check_int("seed", value, minimum=0)
        except (TypeError, ValueError):
            _fail(axis, "an integer >= 0", value)
    if axis == "noise_std":
        if isinstance(value, bool) or not isinstance(value, numbers.Real) \
                or not math.isfinite(value) or value < 0:
            _fail(axis, "a finite number >= 0 (mol/l)", value)
        return float(value)
    if axis == "mismatch":
        return _check_family(axis, value)
    if axis.startswith("mismatch."):
        return _check_factor(axis, value)
    return _hashable(value)


def _hashable(value):
    if isinstance(value, list | tuple):
        return tuple(_hashable(v) for v in value)
    return value


def _check_axis_name(axis):
    if axis in CASE_AXES:
        return
    if axis.startswith("mismatch."):
        if axis[len("mismatch."):] not in MISMATCH_PARAMETERS:
            raise ConfigError(f"unknown axis `{axis}`; the mismatch factors: "
                              f"{', '.join(f'mismatch.{p}' for p in MISMATCH_PARAMETERS)}.")
        return
    _config_key_type(axis)


@dataclass(frozen=True)
class LatinHypercubeSpec:
    """A seeded Latin hypercube over ranges of continuous axes.

    Parameters
    ----------
    n : int
        Number of points, at most :data:`MAX_LHS_POINTS`.
    seed : int
        Seed of :class:`scipy.stats.qmc.LatinHypercube`.
    ranges : tuple of (str, (float, float))
        ``(axis, (low, high))`` with ``low < high``, in the spec's order.
    """

    n: int
    seed: int
    ranges: tuple

    def points(self):
        """The points, one dict ``{axis: value}`` each, in the hypercube's order.

        Returns
        -------
        list of dict
        """
        if not self.ranges:
            return [{}]
        sampler = qmc.LatinHypercube(d=len(self.ranges), rng=np.random.default_rng(self.seed))
        unit = sampler.random(self.n)
        low = [lo for _, (lo, _) in self.ranges]
        high = [hi for _, (_, hi) in self.ranges]
        scaled = qmc.scale(unit, low, high)
        return [{axis: float(row[j]) for j, (axis, _) in enumerate(self.ranges)}
                for row in scaled]


@dataclass(frozen=True)
class SweepSpec:
    """A robustness sweep: the base run configuration and the axes around it.

    Build it with :func:`load_spec` or :meth:`from_dict`; :func:`cstrctl.sweep.design`
    turns it into cases.

    Parameters
    ----------
    name : str
        Title of the report.
    base : RunConfig
        The nominal run configuration every controller and model is built on.
    grid : tuple of (str, tuple)
        ``(axis, values)`` in the spec's order.
    lhs : LatinHypercubeSpec, optional
        The random design crossed with the grid.
    source : str, optional
        The file the spec was read from.
    """

    name: str
    base: RunConfig
    grid: tuple
    lhs: LatinHypercubeSpec | None = None
    source: str | None = field(default=None, compare=False)

    # ---------------------------------------------------------------- building
    @classmethod
    def from_dict(cls, mapping, *, folder=None, source=None):
        """Build and check a spec from nested mappings (a parsed TOML file).

        Parameters
        ----------
        mapping : mapping
            ``{"sweep": {...}, "base": {...}, "grid": {...}, "lhs": {...}}``.
        folder : str, optional
            Folder that ``sweep.base`` is relative to (the spec file's); default the
            current directory.
        source : str, optional
            Where the spec came from (kept for messages and ``sweep.json``).

        Returns
        -------
        SweepSpec

        Raises
        ------
        ConfigError
            Naming the key: an unknown table, key or axis, a value of the wrong type or
            out of range, an axis in both ``[grid]`` and ``[lhs]``, a bad base
            configuration.
        """
        if not isinstance(mapping, Mapping):
            raise ConfigError(f"a sweep spec must be a table; got {type(mapping).__name__}.")
        for name in mapping:
            if name not in SPEC_TABLES:
                raise ConfigError(f"unknown table `{name}` of a sweep spec; known tables: "
                                  f"{', '.join(SPEC_TABLES)}.")
            if not isinstance(mapping[name], Mapping):
                _fail(name, f"a table ([{name}])", mapping[name])
        head = mapping.get("sweep", {})
        for key in head:
            if key not in _SWEEP_KEYS:
                raise ConfigError(f"unknown key `sweep.{key}`; known keys of [sweep]: "
                                  f"{', '.join(_SWEEP_KEYS)}.")
        name = head.get("name", "sweep")
        if not isinstance(name, str) or not name:
            _fail("sweep.name", "a non-empty string", name)
        base = _base_config(head.get("base"), mapping.get("base", {}), folder)
        grid = _grid(mapping.get("grid", {}))
        lhs = _lhs(mapping.get("lhs"))
        both = sorted({a for a, _ in grid} & {a for a, _ in (lhs.ranges if lhs else ())})
        if both:
            raise ConfigError(f"axis `{both[0]}` is in both [grid] and [lhs]: vary it in one.")
        axes = [a for a, _ in grid] + [a for a, _ in (lhs.ranges if lhs else ())]
        if "mismatch" in axes and any(a.startswith("mismatch.") for a in axes):
            raise ConfigError("`mismatch` (a family of plants) and `mismatch.<p>` axes "
                              "cannot be combined: write the factors into the family.")
        return cls(name=name, base=base, grid=grid, lhs=lhs, source=source)

    # ------------------------------------------------------------------ reading
    @property
    def axes(self):
        """Names of the axes the spec varies, grid first."""
        return tuple(a for a, _ in self.grid) + tuple(
            a for a, _ in (self.lhs.ranges if self.lhs else ()))

    @property
    def config_axes(self):
        """The axes that are keys of the run configuration (``section.key``)."""
        return tuple(a for a in self.axes if a.split(".")[0] in CONFIG_SECTIONS)

    def to_dict(self):
        """JSON-ready description: name, base configuration, grid and hypercube.

        Returns
        -------
        dict
        """
        lhs = None if self.lhs is None else {
            "n": self.lhs.n, "seed": self.lhs.seed,
            "ranges": {a: list(r) for a, r in self.lhs.ranges}}
        return {"name": self.name, "base": self.base.to_dict(),
                "grid": {a: [_plain(v) for v in values] for a, values in self.grid},
                "lhs": lhs}

    def digest(self):
        """A hash of everything that decides the cases and their results.

        Returns
        -------
        str
            16 hexadecimal digits of the SHA-256 of :meth:`to_dict` as canonical JSON.
        """
        text = json.dumps(self.to_dict(), sort_keys=True, allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _plain(value):
    if isinstance(value, tuple):
        if value and all(isinstance(v, tuple) and len(v) == 2 and isinstance(v[0], str)
                         for v in value):
            return {k: v for k, v in value}  # a mismatch table
        return [_plain(v) for v in value]
    return value


def _base_config(path, tables, folder):
    if path is not None and not isinstance(path, str):
        _fail("sweep.base", "a path to a run configuration file", path)
    try:
        if path is None:
            return RunConfig.from_dict(tables)
        full = path if os.path.isabs(path) or folder is None else os.path.join(folder, path)
        config = load_config(full)
        return config.replace(**tables) if tables else config
    except FileNotFoundError as exc:
        raise ConfigError(f"`sweep.base`: no such run configuration file: {path!r}.") from exc
    except ConfigError as exc:
        raise ConfigError(f"[base] {exc}") from exc


def _grid(table):
    out = []
    for axis, values in _flatten(table, "").items():
        _check_axis_name(axis)
        key = f"grid.{axis}"
        if not isinstance(values, list) or not values:
            _fail(key, "a non-empty list of values", values)
        checked = []
        for value in values:
            try:
                checked.append(_check_value(axis, value))
            except ConfigError as exc:
                raise ConfigError(rename_keys(str(exc), {axis: key})) from exc
        if len(set(checked)) != len(checked):
            _fail(key, "a list without repetitions", values)
        out.append((axis, tuple(checked)))
    return tuple(out)


def _lhs(table):
    if table is None:
        return None
    flat = _flatten(table, "")
    n = flat.pop("n", None)
    seed = flat.pop("seed", 0)
    try:
        n = check_int("lhs.n", n, minimum=1, maximum=MAX_LHS_POINTS)
        seed = check_int("lhs.seed", seed, minimum=0)
    except (TypeError, ValueError) as exc:
        raise ConfigError(str(exc)) from exc
    ranges = []
    for axis, bounds in flat.items():
        _check_axis_name(axis)
        key = f"lhs.{axis}"
        if axis in ("controller", "scenario", "seed", "mismatch"):
            raise ConfigError(f"`{key}` cannot be drawn from a range: list its values in "
                              f"[grid].")
        if axis.split(".")[0] in CONFIG_SECTIONS and _config_key_type(axis) is not float:
            raise ConfigError(f"`{key}` is not a continuous setting (a float): list its "
                              f"values in [grid].")
        if not isinstance(bounds, list) or len(bounds) != 2:
            _fail(key, "a range [low, high]", bounds)
        for b in bounds:
            if isinstance(b, bool) or not isinstance(b, numbers.Real) or not math.isfinite(b):
                _fail(key, "a range [low, high] of finite numbers", bounds)
            if axis.split(".")[0] not in CONFIG_SECTIONS:  # config keys: checked per case
                try:
                    _check_value(axis, b)
                except ConfigError as exc:
                    raise ConfigError(rename_keys(str(exc), {axis: key})) from exc
        low, high = bounds
        if not low < high:
            _fail(key, "a range [low, high] with low < high", bounds)
        ranges.append((axis, (float(low), float(high))))
    if not ranges:
        raise ConfigError("[lhs] needs at least one range `axis = [low, high]` besides `n` "
                          "and `seed`.")
    return LatinHypercubeSpec(n=n, seed=seed, ranges=tuple(ranges))


def load_spec(path):
    """Read and check a sweep spec from a TOML file.

    Parameters
    ----------
    path : str or os.PathLike
        UTF-8 TOML file with the tables ``[sweep]``, ``[base]``, ``[grid]``, ``[lhs]``.

    Returns
    -------
    SweepSpec

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ConfigError
        If the file is not valid TOML or a key or value is wrong (the message names the
        file and the key). The cases' values are checked by :func:`cstrctl.sweep.design`.
    """
    path = os.fspath(path)
    mapping = read_toml(path)
    try:
        return SweepSpec.from_dict(mapping, folder=os.path.dirname(os.path.abspath(path)),
                                   source=path)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
