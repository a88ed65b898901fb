"""The results table of a sweep on disk: ``DIR/results.parquet``, written in atomic chunks.

Rows arrive one case at a time. Each batch is written at once as a small Parquet file in
``DIR/chunks/`` (to a hidden temporary name, then renamed: a file is either whole or
absent), and every :data:`COMPACT_EVERY` chunks, and at the end, the chunks are merged
into ``DIR/results.parquet`` (again through a temporary file, flushed to the disk, and
``os.replace``) and removed. So a sweep killed at any moment loses only the cases in flight: what
:meth:`ResultStore.read` finds (the table and the chunks left over) is every case that
finished. A case appears once: a later row of the same ``case_id`` replaces an earlier
``lost`` one. The columns have fixed dtypes (the design's inputs and
:data:`cstrctl.sweep.tasks.METRIC_DTYPES`), so the table does not depend on how the rows
were chunked.
"""

from __future__ import annotations

import glob
import logging
import os
import time

from cstrctl.data import atomic_write, stale_temporaries

__all__ = ["COMPACT_EVERY", "FLUSH_INTERVAL", "ResultStore"]

#: Chunks merged into ``results.parquet`` at once.
COMPACT_EVERY = 200
#: Rows that arrive within this many seconds of the last chunk wait for the next one (s);
#: the last of them is written when the sweep ends or is interrupted.
FLUSH_INTERVAL = 0.05
_log = logging.getLogger("cstrctl.sweep")
#: Priority of a row's status when one case has several rows.
_RANK = {"lost": 0, "error": 1, "ok": 1}


def _pandas():
    try:
        import pandas as pd  # optional dependency (the sweep extra), heavy to import
    except ModuleNotFoundError as exc:
        raise ModuleNotFoundError("`cstrctl sweep` needs pandas and pyarrow: pip install "
                                  "'cstrctl[sweep]'.") from exc
    return pd


def _write_parquet(table, path, *, sync=True, plain=False):
    """Write a pyarrow `table` to `path` as Parquet, atomically (:func:`atomic_write`).

    `sync` also flushes the file to the disk first (against a crash of the machine; a
    killed process loses nothing written before the rename either way); `plain` writes
    without compression, dictionaries or statistics (a chunk: four times quicker).
    """
    import pyarrow.parquet as pq  # optional dependency (the sweep extra)

    options = {"compression": "none", "use_dictionary": False,
               "write_statistics": False} if plain else {}
    with atomic_write(path, fsync=sync) as fh:
        pq.write_table(table, fh, **options)


class ResultStore:
    """The results of one sweep folder.

    Parameters
    ----------
    folder : str or os.PathLike
        The sweep's ``DIR`` (created if missing).
    dtypes : dict
        Column -> pandas dtype, in the table's column order.
    """

    def __init__(self, folder, dtypes):
        self.folder = os.fspath(folder)
        self.dtypes = dict(dtypes)
        self.path = os.path.join(self.folder, "results.parquet")
        self.chunk_dir = os.path.join(self.folder, "chunks")
        os.makedirs(self.chunk_dir, exist_ok=True)
        for stale in stale_temporaries(self.chunk_dir) + \
                stale_temporaries(self.folder, "results.parquet"):
            os.unlink(stale)  # a write that was interrupted: its rows are in no file
        self._buffer = []
        self._last = 0.0
        self._schema = None
        self._n_chunks = len(self._chunk_files())
        self._seq = self._next_seq()

    # ------------------------------------------------------------------ reading
    def _chunk_files(self):
        return sorted(glob.glob(os.path.join(self.chunk_dir, "chunk-*.parquet")))

    def _next_seq(self):
        files = self._chunk_files()
        return 1 + max((int(os.path.basename(f)[6:-8]) for f in files), default=0)

    def frame(self, rows):
        """Rows as a DataFrame with the store's columns and dtypes.

        Parameters
        ----------
        rows : list of dict

        Returns
        -------
        pandas.DataFrame
        """
        pd = _pandas()
        frame = pd.DataFrame.from_records(rows, columns=list(self.dtypes))
        return self._typed(frame)

    def _typed(self, frame):
        pd = _pandas()
        missing = [c for c in self.dtypes if c not in frame.columns]
        for column in missing:
            frame[column] = pd.Series([None] * len(frame), dtype="object")
        frame = frame[list(self.dtypes)]
        return frame.astype(self.dtypes)

    def _arrow(self, rows):
        """Rows as a pyarrow table of the store's schema (cheaper than through pandas)."""
        import pyarrow as pa  # optional dependency (the sweep extra)

        if self._schema is None:  # the dtypes come back from self.dtypes when read
            empty = pa.Table.from_pandas(self.frame([]), preserve_index=False)
            self._schema = empty.schema.remove_metadata()
        return pa.Table.from_pylist([{c: r.get(c) for c in self.dtypes} for r in rows],
                                    schema=self._schema)

    def _read_chunk(self, path):
        pd = _pandas()
        try:
            return pd.read_parquet(path, engine="pyarrow")
        except (OSError, ValueError) as exc:  # damaged by a crash of the machine
            _log.warning("ignoring the unreadable chunk %s (its cases run again on "
                         "--resume): %s", path, exc)
            return None

    def read(self):
        """Every finished case: the table and the chunks not merged yet, one row a case.

        Returns
        -------
        pandas.DataFrame
            Sorted by ``case``; empty (with the columns) before the first row.
        """
        pd = _pandas()
        parts = []
        if os.path.exists(self.path):
            parts.append(pd.read_parquet(self.path, engine="pyarrow"))
        parts += [self._read_chunk(f) for f in self._chunk_files()]
        parts = [self._typed(p) for p in parts if p is not None and len(p)]
        if not parts:
            return self.frame([])
        table = pd.concat(parts, ignore_index=True)
        rank = table["status"].map(_RANK).fillna(0).astype("int64")
        order = table.assign(_rank=rank, _pos=range(len(table)))
        order = order.sort_values(["case_id", "_rank", "_pos"], kind="stable")
        table = order.drop_duplicates("case_id", keep="last").drop(columns=["_rank", "_pos"])
        return table.sort_values("case", kind="stable").reset_index(drop=True)

    def done(self):
        """The ``case_id`` of every case that finished (``ok`` or ``error``; not ``lost``).

        Returns
        -------
        set of str
        """
        table = self.read()
        return set(table.loc[table["status"] != "lost", "case_id"])

    # ------------------------------------------------------------------ writing
    def add(self, row):
        """Add one row; written at once unless the last chunk is under 50 ms old.

        Parameters
        ----------
        row : dict
            One case's row.
        """
        self._buffer.append(row)
        if time.monotonic() - self._last >= FLUSH_INTERVAL:
            self.flush()

    def _write_chunk(self):
        if self._buffer:
            path = os.path.join(self.chunk_dir, f"chunk-{self._seq:08d}.parquet")
            _write_parquet(self._arrow(self._buffer), path, sync=False, plain=True)
            self._seq += 1
            self._n_chunks += 1
            self._buffer = []
        self._last = time.monotonic()

    def flush(self):
        """Write the rows not written yet as one chunk; merge when enough chunks wait."""
        self._write_chunk()
        if self._n_chunks >= COMPACT_EVERY:
            self.compact()

    def compact(self):
        """Merge the chunks into ``results.parquet`` (atomically) and remove them.

        Returns
        -------
        pandas.DataFrame
            The table as written.
        """
        self._write_chunk()
        files = self._chunk_files()
        import pyarrow as pa  # optional dependency (the sweep extra)

        table = self.read()
        _write_parquet(pa.Table.from_pandas(table, preserve_index=False), self.path)
        for f in files:  # a kill here leaves chunks that repeat rows: read() keeps one
            os.unlink(f)
        self._n_chunks = 0
        return table
