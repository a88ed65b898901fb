"""File plumbing shared by the record's formats: atomic writes (and the temporaries a
killed writer leaves), what a file is, its format from its name, and the pieces every
reader shares (sample time from a time column, segments from labels, the fields of a
record with their lengths checked).

Private: :mod:`cstrctl.data.formats` and :mod:`cstrctl.data._dataset` use it.
"""

from __future__ import annotations

import contextlib
import glob
import os
import uuid

import numpy as np

from cstrctl._constants import DATA_FORMATS
from cstrctl._validate import check_finite_positive
from cstrctl._version import __version__

__all__ = ["FRAME", "GAP_HINT", "IMPORT_HINT", "atomic_write", "describe_file", "file_format",
           "file_kind", "finite_values", "record_fields", "sample_time", "segment_starts_of",
           "signal_table", "stale_temporaries", "where"]

#: File name endings of each format (lower case).
_EXTENSIONS = {".csv": "csv", ".tsv": "csv", ".txt": "csv", ".mat": "mat", ".npz": "npz"}

#: Relative deviation of a time step from the mean step that still counts as uniform
#: sampling (times printed with a few digits); the sample time given with a time column
#: must agree with the column's to the same tolerance.
_TIME_RTOL = 1e-3

#: What to run instead, quoted in the errors of a file given to the wrong reader.
IMPORT_HINT = "or convert it once with `cstrctl import {path} --dt DT --out data.npz`"

#: The source named in the errors about a DataFrame (a file is named by its path).
FRAME = "the DataFrame"

#: What to do about a gap (NaN, infinity) in a record.
GAP_HINT = ("cstrctl needs a complete record: fill the gap, or cut the record there and "
            "mark the parts with a segment column")


def where(source, name=None, role="column"):
    """``'f.csv', column 'w1'``: the place an error is about (a file, or the DataFrame)."""
    text = source if source == FRAME else repr(source)
    return text if name is None else f"{text}, {role} {name!r}"


def finite_values(place, values, index_name):
    """`values` as float, or a ValueError naming the first non-finite element.

    `index_name` is ``'element'`` (MATLAB's 1-based index) or ``'sample'`` (0-based).
    """
    values = np.asarray(values, dtype=float)
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        k = int(bad[0])
        at = f"element {k + 1} (MATLAB index)" if index_name == "element" else f"sample {k}"
        raise ValueError(f"{place}: {at} is {values[k]}, not finite ({bad.size} such "
                         f"value(s)); {GAP_HINT}.")
    return values


def _uniform_dt(place, t):
    """The sample time of a time vector, or a ValueError unless it is uniformly spaced."""
    if t.size < 2:
        raise ValueError(f"{place}: a time column needs at least 2 samples to give the "
                         f"sample time; got {t.size}: pass `dt` instead.")
    steps = np.diff(t)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise ValueError(f"{place}: the time must increase from sample to sample; it goes "
                         f"from {t[k]} to {t[k + 1]} at sample {k + 1}.")
    dt = (t[-1] - t[0]) / (t.size - 1)
    if np.max(np.abs(steps - dt)) > _TIME_RTOL * dt:
        raise ValueError(f"{place}: the samples are not uniformly spaced (steps from "
                         f"{steps.min():g} to {steps.max():g} s, mean {dt:g} s); resample "
                         "the record, or pass `dt` alone to take the samples as uniformly "
                         "spaced.")
    # the step that gives the times back exactly (a record written with its t = k dt), else
    # the shortest decimal that is the mean step to rounding (0.2, not 0.19999999999999998)
    short = next((float(f"{dt:.{digits}g}") for digits in range(1, 18)
                  if abs(float(f"{dt:.{digits}g}") - dt) <= 1e-12 * dt), float(dt))
    k = np.arange(t.size)
    for step in (short, float(steps[0])):
        if np.array_equal(t[0] + step * k, t):
            return step
    return short


def sample_time(source, dt, *, t=None, time_argument="time_column", stored=None,
                stored_name=None):
    """One sample time from `dt`, a time vector `t` and a stored scalar, checked to agree.

    `time_argument` names the reader's time parameter and `stored_name` the scalar
    variable looked for (if any), for the message when none is given.
    """
    found = []
    kind = time_argument.split("_")[1]  # column or variable
    if dt is not None:
        found.append(("`dt`", check_finite_positive("dt", dt)))
    if t is not None:
        found.append((f"the time {kind}", _uniform_dt(where(source), t)))
    if stored is not None:
        found.append((f"the variable {stored_name!r}", stored))
    if not found:
        store = "" if stored_name is None else \
            f", or store it in the file as the scalar variable {stored_name!r}"
        raise ValueError(f"{where(source)}: the sample time is unknown: pass `dt` (s), or "
                         f"name the {kind} of sample times with "
                         f"`{time_argument}`{store}.")
    (first, value), *others = found
    for name, other in others:
        if abs(other - value) > _TIME_RTOL * value:
            raise ValueError(f"{where(source)}: {first} gives a sample time of {value:g} s "
                             f"but {name} gives {other:g} s.")
    return value


def segment_starts_of(labels):
    """Segment starts where a per-sample label changes (one segment without labels)."""
    if labels is None:
        return (0,)
    return (0, *(int(k) + 1 for k in np.flatnonzero(np.diff(labels) != 0)))


def record_fields(source, kind, u, y, dt, segment_starts, names):
    """The IODataset keyword arguments, with the lengths checked against each other."""
    if u.size != y.size:
        raise ValueError(f"{where(source)}: `u` ({names['u']!r}) has {u.size} samples but "
                         f"`y` ({names['y']!r}) has {y.size}; they must have the same "
                         "length.")
    if u.size == 0:
        raise ValueError(f"{where(source)}: `u` ({names['u']!r}) and `y` ({names['y']!r}) "
                         "are empty; a record needs at least one sample.")
    file = source if source == FRAME else os.path.basename(source)
    metadata = {"source": f"cstrctl.data.formats.read_{kind}", "file": file,
                "names": {k: v for k, v in names.items() if v is not None},
                "cstrctl_version": __version__}
    return {"u": u, "y": y, "dt": dt, "segment_starts": segment_starts,
            "metadata": metadata}


#: The name of a temporary file of :func:`atomic_write`: hidden, the target's name, a
#: random tag, ``.tmp`` (so that no reader's pattern for the targets matches it).
_TEMPORARY = ".{name}.{tag}.tmp"


@contextlib.contextmanager
def atomic_write(path, mode="wb", *, fsync=False):
    """A file object whose contents replace `path` only once written whole.

    The data go to a temporary file in the target's folder (:func:`stale_temporaries`
    finds those an interrupted process left), renamed into place when the block ends; on
    any error (or interrupt) the temporary file is removed and `path` is left as it was.
    Unlike ``tempfile.mkstemp`` (mode 0600) the file gets the umask's mode.

    Parameters
    ----------
    path : str or os.PathLike
        Target file; its folder must exist.
    mode : {'wb', 'w'}, default='wb'
        Binary, or text (UTF-8, newlines as written).
    fsync : bool, default=False
        Also flush the data to the disk before the rename, so that a crash of the
        machine (not only of the process) leaves the old file or the whole new one.

    Yields
    ------
    file object
    """
    path = os.fspath(path)
    folder, name = os.path.split(os.path.abspath(path))
    tmp = os.path.join(folder, _TEMPORARY.format(name=name, tag=uuid.uuid4().hex))
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        text = {"encoding": "utf-8", "newline": ""} if "b" not in mode else {}
        with os.fdopen(fd, mode, **text) as fh:
            yield fh
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):  # never mask the error itself
            os.unlink(tmp)
        raise


def stale_temporaries(folder, name="*"):
    """The temporary files of :func:`atomic_write` left in `folder` by a killed process.

    Parameters
    ----------
    folder : str or os.PathLike
    name : str, default='*'
        The targets' name, or a glob pattern of them.

    Returns
    -------
    list of str
        Paths; their contents were never renamed into place, so they can be removed.
    """
    pattern = _TEMPORARY.format(name=name, tag="*")
    return sorted(glob.glob(os.path.join(glob.escape(os.fspath(folder)), pattern)))


def file_format(path, format=None):
    """The format of a data file: `format` when given, else from its extension.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    format : {'csv', 'mat', 'npz'}, optional
        The format, whatever the extension.

    Returns
    -------
    str
        One of :data:`cstrctl._constants.DATA_FORMATS`.

    Raises
    ------
    ValueError
        If `format` is not one of them, or the extension is not one cstrctl reads.
    """
    path = os.fspath(path)
    if format is not None:
        if format not in DATA_FORMATS:
            raise ValueError(f"`format` must be one of {DATA_FORMATS}; got {format!r}.")
        return format
    ext = os.path.splitext(path)[1].lower()
    if ext not in _EXTENSIONS:
        got = f"its extension {ext!r}" if ext else "it has no extension"
        raise ValueError(f"{path!r}: unknown data format ({got}); cstrctl reads .csv (and "
                         ".tsv, .txt), .mat and .npz files: save the data in one of them "
                         "(a spreadsheet as CSV), or pass `format`.")
    return _EXTENSIONS[ext]


def file_kind(path):
    """What a file is, from its first bytes.

    Parameters
    ----------
    path : str or os.PathLike
        An existing file.

    Returns
    -------
    {'zip', 'empty', 'npy', 'mat', 'pickle', 'text', 'binary'}
        ``'zip'`` for an ``.npz``; ``'mat'`` for a MATLAB v5-v7.3 file (text header) or
        an HDF5 file.
    """
    with open(os.fspath(path), "rb") as fh:
        head = fh.read(4096)
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        return "zip"
    if not head:
        return "empty"
    if head.startswith(b"\x93NUMPY"):
        return "npy"
    if head.startswith(b"MATLAB") or head[:8] == b"\x89HDF\r\n\x1a\n":
        return "mat"
    if head[:1] == b"\x80" and head[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05"):
        return "pickle"
    if b"\x00" not in head and all(b >= 32 or b in b"\t\r\n" for b in head):
        return "text"
    return "binary"


def describe_file(path):
    """What a file that is not an ``.npz`` archive is, and how to read it; None for a zip.

    Reads the first bytes only (:func:`file_kind`): an ``.npz`` is a zip archive;
    anything else is named (empty, a single ``.npy`` array, a MATLAB file, a Python
    pickle, text) with the reader to use instead, so a CSV given to
    :meth:`~cstrctl.data.IODataset.load` is not told to load pickles.

    Parameters
    ----------
    path : str or os.PathLike
        An existing file.

    Returns
    -------
    str or None
        A sentence for an error message, or None when the file is a zip archive.
    """
    path = os.fspath(path)
    kind = file_kind(path)
    hint = IMPORT_HINT.format(path=path)
    sentences = {
        "zip": None,
        "empty": "it is empty",
        "npy": "it is a single .npy array, not an .npz archive of a record: build the "
               "record with IODataset(u=..., y=..., dt=...)",
        "mat": f"it is a MATLAB .mat file: read it with IODataset.from_mat(path), {hint}",
        "pickle": "it is a Python pickle, which cstrctl never loads (unpickling runs code)",
        "text": "it is a text file (CSV?), not an .npz archive: read it with "
                f"IODataset.from_csv(path, dt=...), {hint}",
        "binary": "it is not an .npz (zip) archive",
    }
    return sentences[kind]


def signal_table(dataset):
    """``{column: values}`` of a record: t, u, y, and segment (labels 0, 1, ...)."""
    labels = np.zeros(dataset.n_samples, dtype=int)
    for start in dataset.segment_starts[1:]:
        labels[start:] += 1
    return {"t": dataset.t, "u": np.ravel(dataset.u), "y": np.ravel(dataset.y),
            "segment": labels}


