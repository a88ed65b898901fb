"""Argument checks shared by the modules, with one message form:
name the argument, say what was expected, say what was got."""

from __future__ import annotations

import numbers
import re

import numpy as np

__all__ = ["as_float_array", "check_finite_positive", "check_int", "check_rng",
           "int_seed", "rename_keys"]


def check_finite_positive(name, value, *, allow_zero=False):
    """Return `value` as float, or raise ValueError unless it is finite and > 0 (>= 0)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"`{name}` must be a real number; got {type(value).__name__}.")
    value = float(value)
    ok = value >= 0 if allow_zero else value > 0
    if not (np.isfinite(value) and ok):
        expected = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"`{name}` must be a finite number {expected}; got {value}.")
    return value


def check_int(name, value, *, minimum=None, maximum=None):
    """Return `value` as int, or raise TypeError/ValueError naming `name`.

    `maximum` bounds values that could not run in reasonable time or memory; the message
    gives the allowed range.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"`{name}` must be an integer; got {type(value).__name__}.")
    value = int(value)
    if minimum is not None and value < minimum:
        raise ValueError(f"`{name}` must be an integer >= {minimum}; got {value}.")
    if maximum is not None and value > maximum:
        low = "" if minimum is None else f"{minimum} <= "
        raise ValueError(f"`{name}` must be an integer {low}n <= {maximum} (larger values "
                         f"cannot run in reasonable time or memory); got {value}.")
    return value


def check_rng(rng):
    """A ``numpy.random.Generator`` from a seed, a Generator or None (fresh entropy)."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or (isinstance(rng, numbers.Integral) and not isinstance(rng, bool)):
        return np.random.default_rng(rng)
    raise TypeError(f"`rng` must be an int seed, a numpy Generator or None; "
                    f"got {type(rng).__name__}.")


def int_seed(value):
    """An integer seed as int (numpy integers too), anything else (None, a RandomState
    instance, a bool) as None."""
    if isinstance(value, numbers.Integral) and not isinstance(value, bool):
        return int(value)
    return None


def as_float_array(name, value, *, shape, allow_column=False):
    """A finite float array of the given shape (None = any length), or a clear error.

    With ``allow_column`` a ``(n, 1)`` column is accepted for shape ``(None,)`` and
    flattened.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"`{name}` must be an array of numbers; got {type(value).__name__}."
                        ) from exc
    if allow_column and arr.ndim == 2 and arr.shape[1] == 1 and len(shape) == 1:
        arr = arr[:, 0]
    matches = arr.ndim == len(shape) and all(
        want is None or want == got for want, got in zip(shape, arr.shape, strict=True))
    if not matches:
        wanted = "(" + ", ".join("n" if s is None else str(s) for s in shape) + \
            ("," if len(shape) == 1 else "") + ")"
        if allow_column and len(shape) == 1:
            wanted += " or (n, 1)"
        raise ValueError(f"`{name}` must have shape {wanted}; got {arr.shape}.")
    if not np.isfinite(arr).all():  # the method: no np.all wrapper on every call
        raise ValueError(f"`{name}` must be finite; got NaN or inf.")
    return arr


def rename_keys(message, renames):
    """`message` with the keys it names in backticks written as `renames` says.

    A key is named where a name in backticks starts with it, followed by the closing
    backtick, an index (``[``), a dot or a space; longer keys are matched first
    (``n_samples`` before ``n``) and every place is renamed once. So an object's error
    speaks in the names of the file or the table it was built from.

    Parameters
    ----------
    message : str
    renames : mapping of str to str
        Old key -> new key, e.g. ``{"hold": "custom[0].hold"}``.

    Returns
    -------
    str
        The message (unchanged when it names none of the keys).

    Examples
    --------
    >>> rename_keys("`N2` must be >= `Nu`; got N2=1.", {"N2": "mpc.N2", "Nu": "mpc.Nu"})
    '`mpc.N2` must be >= `mpc.Nu`; got N2=1.'
    >>> rename_keys("`hold[1]` must be > 0.", {"hold": "custom[2].hold"})
    '`custom[2].hold[1]` must be > 0.'
    """
    if not renames:
        return message
    keys = "|".join(re.escape(key) for key in sorted(renames, key=len, reverse=True))
    return re.sub(rf"`({keys})(?=[`\[. ])", lambda m: f"`{renames[m.group(1)]}", message)
