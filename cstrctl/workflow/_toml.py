"""Map TOML tables onto configuration objects, generically, with the key named in errors.

A section is described by a :class:`Section`: the class it builds, the type of each key
(read from the dataclass fields and their annotations, or from the default values of a
keyword signature), the values of the keys left out (a preset, or values inherited from
an earlier section) and the keys the run sets itself. The objects check their own values;
this module only checks the TOML types, lists unknown keys, and turns the objects'
``ValueError``/``TypeError`` into a :class:`ConfigError` naming ``section.key``.
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from cstrctl._validate import rename_keys

__all__ = ["ConfigError", "Section", "build", "dataclass_keys", "plain", "read_toml",
           "value_keys", "values_of"]


class ConfigError(ValueError):
    """A configuration value or key is wrong; the message names the key in full.

    A subclass of ``ValueError`` (the CLI reports it as a one-line error).
    """


ConfigError.__module__ = "cstrctl.workflow"  # its public home


def read_toml(path):
    """The tables of a UTF-8 TOML file (a run configuration or a sweep spec).

    Parameters
    ----------
    path : str
        The file.

    Returns
    -------
    dict

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ConfigError
        Naming the file, if it is not UTF-8 text or not valid TOML.
    """
    with open(path, "rb") as fh:
        raw = fh.read()
    try:
        return tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a UTF-8 text file ({exc}).") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc


def _fail(key, expected, got):
    raise ConfigError(f"`{key}` must be {expected}; got {got!r}.")


@dataclass(frozen=True)
class Section:
    """How one TOML table becomes one configuration object.

    Parameters
    ----------
    make : callable
        Builds the object from keyword values (usually the class itself).
    keys : mapping of str to type
        The keys a user may set and their types (``int``, ``float``, ``tuple | None``...).
    base : callable, optional
        ``base(built)`` gives the values of keys left out, and of the `fixed` ones, from
        the sections built before (``built``: name -> object); default: none (the
        object's own defaults apply).
    fixed : mapping of str to str, default={}
        Keys the run sets (not settable in this table), each with where its value comes
        from, e.g. ``{"dt": "data.dt"}``.
    children : mapping of str to Section, default={}
        Sub-tables (``[models.paper]``) built first and passed to `make` by name.
    values : callable, optional
        ``values(obj)`` gives the settable values of a built object (default: the
        attributes named in `keys`).
    """

    make: Callable
    keys: Mapping
    base: Callable | None = None
    fixed: Mapping = field(default_factory=dict)
    children: Mapping = field(default_factory=dict)
    values: Callable | None = None


def dataclass_keys(cls, exclude=()):
    """``{field: type}`` of a dataclass, from its annotations, without `exclude`."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)
            if f.init and f.name not in exclude}


def value_keys(defaults, exclude=()):
    """``{name: type}`` from default values (``None`` accepts any TOML value)."""
    return {name: (object if value is None else type(value))
            for name, value in defaults.items() if name not in exclude}


def values_of(section, obj):
    """The settable values of `obj` built by `section` (children included)."""
    if section.values is not None:
        out = dict(section.values(obj))
    else:
        out = {key: getattr(obj, key) for key in section.keys}
    for name, child in section.children.items():
        out[name] = values_of(child, getattr(obj, name))
    return out


def plain(value):
    """A JSON/TOML-friendly copy: tuples become lists, mappings dicts."""
    if isinstance(value, tuple | list):
        return [plain(v) for v in value]
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    return value


def _tuples(value):
    """TOML arrays (lists) as tuples, recursively."""
    if isinstance(value, list | tuple):
        return tuple(_tuples(v) for v in value)
    return value


def _coerce(key, hint, value):
    """Check a TOML value against a key's type; arrays become tuples, ints floats."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        allowed = tuple(typing.get_origin(t) or t for t in typing.get_args(hint))
    else:
        allowed = (typing.get_origin(hint) or hint,)
    if value is None and type(None) in allowed:
        return None
    if tuple in allowed:
        if not isinstance(value, list | tuple):
            _fail(key, "a list", value)
        return _tuples(value)
    if float in allowed:
        if isinstance(value, bool) or not isinstance(value, int | float):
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
    return _tuples(value)


def _name_keys(message, path, keys):
    """The object's message with each `key` it names written in full (`section.key`)."""
    named = rename_keys(message, {key: f"{path}.{key}" for key in keys})
    return named if named != message else f"[{path}] {message}"


def build(section, path, table, built):
    """Build the object of `section` from `table` (the TOML table at `path`).

    Parameters
    ----------
    section : Section
    path : str
        The table's name in the file, e.g. ``"models.paper"``.
    table : mapping
        The parsed table (keys the user set).
    built : dict
        Sections built so far (name -> object), read by ``section.base``.

    Returns
    -------
    object

    Raises
    ------
    ConfigError
        Naming the key: not a table, an unknown key, a key the run sets, a value of the
        wrong type, or a value the object rejects.
    """
    if not isinstance(table, Mapping):
        raise ConfigError(f"`{path}` must be a table (a [{path}] section); got "
                          f"{type(table).__name__}.")
    known = (*section.keys, *section.children)
    for key in table:
        if key in section.fixed:
            raise ConfigError(f"`{path}.{key}` cannot be set in [{path}]: the run takes it "
                              f"from `{section.fixed[key]}`.")
        if key not in known:
            raise ConfigError(f"unknown configuration key `{path}.{key}`; known keys of "
                              f"[{path}]: {', '.join(known)}.")
    values = dict(section.base(built)) if section.base is not None else {}
    for key, value in table.items():
        if key not in section.children:
            values[key] = _coerce(f"{path}.{key}", section.keys[key], value)
    for name, child in section.children.items():
        values[name] = build(child, f"{path}.{name}", table.get(name, {}), built)
    try:
        return section.make(**values)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(_name_keys(str(exc), path, (*section.keys, *section.fixed))
                          ) from exc
