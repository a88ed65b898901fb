"""The control model the benchmarks run, fitted once and cached under the temporary folder.

The cache is keyed on what the model's weights depend on: the recipe (its
:class:`~cstrctl.narx.NARXModel` parameters), the records of
:data:`cstrctl.narx.CONTROL_DATA`, the seed and the package's source (every module: the
plant, the excitation, the data and the NARX code and what they import); a change of any
of them fits afresh instead of reading a stale model. The fit runs BLAS on one thread, as
``cstrctl run`` fits it (its weights depend on the round-off of threaded sums), and the
model is saved whole or not at all (``NARXModel.save``), so benchmarks started side by
side read a finished file; one that cannot be read is fitted again.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
import time
import warnings
from pathlib import Path

import cstrctl
from cstrctl.data import IdentificationConfig, concatenate_records, generate_identification_data
from cstrctl.narx import CONTROL_DATA, CONTROL_PARAMS, NARXModel

__all__ = ["cached_control_model"]

def _source_digest():
    """SHA-1 of the package's source files, in path order."""
    root = Path(cstrctl.__file__).parent
    digest = hashlib.sha1()
    for file in sorted(root.rglob("*.py")):
        digest.update(file.relative_to(root).as_posix().encode())
        digest.update(file.read_bytes())
    return digest.hexdigest()


def cached_control_model(path=None, params=None, *, name="tank", random_state=0):
    """The control model from `path`, else the recipe `params` fitted once and cached.

    Parameters
    ----------
    path : str or Path, optional
        A saved model (``NARXModel.save``) to load instead.
    params : dict, optional
        The recipe's :class:`~cstrctl.narx.NARXModel` parameters; default
        :data:`~cstrctl.narx.CONTROL_PARAMS` (then the model is
        :func:`~cstrctl.narx.fit_control_model`'s).
    name : str, default='tank'
        The recipe's name, in the cache file's name.
    random_state : int, default=0
        Seed of the initial weights.

    Returns
    -------
    NARXModel
    """
    if path:
        return NARXModel.load(path)
    from threadpoolctl import threadpool_limits

    params = CONTROL_PARAMS if params is None else params
    key = json.dumps([params, CONTROL_DATA, random_state, cstrctl.__version__,
                      _source_digest()], sort_keys=True, default=str)
    cached = (Path(tempfile.gettempdir())
              / f"cstrctl-control-model-{name}-{hashlib.sha1(key.encode()).hexdigest()[:12]}.npz")
    if cached.exists():
        try:
            return NARXModel.load(cached)
        except (OSError, ValueError) as exc:  # not a model file: fit it again
            print(f"# {cached} unreadable ({exc}): fitting again")
    start = time.perf_counter()
    with warnings.catch_warnings(), threadpool_limits(1):
        warnings.simplefilter("ignore")
        records = [generate_identification_data(IdentificationConfig(**c))
                   for c in CONTROL_DATA]  # as fit_control_model simulates them
        model = NARXModel(**params, random_state=random_state).fit(
            concatenate_records(records))
    model.save(cached)
    print(f"# fitted the {name} control model in {time.perf_counter() - start:.0f} s, "
          f"cached as {cached}")
    return model
