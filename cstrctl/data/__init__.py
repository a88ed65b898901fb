"""Input-output records of the CSTR: the dataset, its file formats, the identification
experiment, and the operations on records.

- :class:`IODataset` (:mod:`cstrctl.data._dataset`): a sampled SISO record, time first,
  with the starts of its continuous segments; atomic ``.npz`` save/load; split, noise,
  plot.
- :mod:`cstrctl.data.formats`: the formats users have: CSV, MATLAB ``.mat`` (vectors, or
  the cell arrays of ``con2seq``), plain ``.npz`` arrays and pandas DataFrames, behind
  :meth:`IODataset.from_file`, :meth:`IODataset.from_csv`, :meth:`IODataset.from_mat`,
  :meth:`IODataset.to_dataframe` and the others (``docs/data-formats.md``).
- :mod:`cstrctl.data.experiment`: :class:`IdentificationConfig` and
  :func:`generate_identification_data`, the identification experiment on the simulated
  plant.
- :mod:`cstrctl.data.records`: :func:`decimate_io`, :func:`concatenate_records`, used by
  the NARX training (:mod:`cstrctl.narx`) and the validation.
"""

from cstrctl.data._dataset import IODataset

# `atomic_write`: a file replaced only once written whole, and `stale_temporaries`: what
# a killed writer left (private, kept importable from here for the package's other writers)
from cstrctl.data._files import atomic_write as atomic_write
from cstrctl.data._files import stale_temporaries as stale_temporaries
from cstrctl.data.experiment import (
    MAX_SAMPLES,
    IdentificationConfig,
    generate_identification_data,
)

# `_check_record`: the record check the NARX model and its embedding share (private, kept
# importable from here)
from cstrctl.data.records import _check_record as _check_record
from cstrctl.data.records import concatenate_records, decimate_io

__all__ = ["MAX_SAMPLES", "IODataset", "IdentificationConfig",
           "concatenate_records", "decimate_io", "generate_identification_data"]
