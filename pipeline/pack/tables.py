"""Deterministic Parquet for the pack's tables, and a content hash independent of Parquet.

Parquet files embed the version of the library that wrote them (``created_by``)
and pandas adds its own metadata; we write through pyarrow without pandas
metadata, with fixed writer options, and pin pyarrow in the lock file. Because a
file hash alone would change with any pyarrow upgrade, the manifest also holds a
hash of the table *contents* (column names, types and values), which does not.
"""

from __future__ import annotations

import hashlib

from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

if TYPE_CHECKING:
    import pandas as pd

_WRITE_OPTIONS = dict(compression="zstd", compression_level=9, use_dictionary=False,
                      write_statistics=False, data_page_version="2.0", version="2.6")


def to_arrow(frame: pd.DataFrame) -> pa.Table:
    """Arrow table of ``frame``: text columns as strings, numbers as float64 or int64."""
    import pandas as pd  # here, not at the top: Pack.table reads through this module with pyarrow alone

    arrays, names = [], []
    for name in frame.columns:
        col = frame[name]
        if pd.api.types.is_bool_dtype(col):
            arrays.append(pa.array(col.to_numpy(), type=pa.bool_()))
        elif pd.api.types.is_integer_dtype(col):
            arrays.append(pa.array(col.to_numpy(), type=pa.int64()))
        elif pd.api.types.is_float_dtype(col):
            arrays.append(pa.array(col.to_numpy(dtype=float), type=pa.float64()))
        else:
            arrays.append(pa.array([str(v) for v in col], type=pa.string()))
        names.append(str(name))
    return pa.Table.from_arrays(arrays, names=names)


# Why the reads below look the way they do (exit status 134, "terminate called without an active
# exception", in about half the runs of a build that fails a QA gate with pyarrow 26): pq.read_table
# goes through the dataset scanner, whose row-group generator runs on Arrow's thread pool and can drop
# the last reference to the file reader there. When that happens while the interpreter finalizes, the
# reader's buffer -- a wrapper of our Python bytes -- needs the GIL to be freed; take_gil then ends the
# pool thread with pthread_exit, whose forced unwind through C++ frames calls std::terminate (backtrace
# in docs/reproducibility.md; apache/arrow#34314). So: a synchronous ParquetFile read, closed here, of
# an Arrow-owned copy of the bytes (nothing of Python is left for an Arrow thread to free), and writes
# into an Arrow output stream (no Python file object either). tests/test_cli_battery.py runs a build
# with a failing gate 20 times.
def parquet_bytes(frame: pd.DataFrame) -> bytes:
    sink = pa.BufferOutputStream()
    pq.write_table(to_arrow(frame), sink, **_WRITE_OPTIONS)
    return sink.getvalue().to_pybytes()


def content_sha256(table: pa.Table) -> str:
    """SHA-256 over column names, Arrow types and values, in column order."""
    h = hashlib.sha256()
    for name, column in zip(table.column_names, table.columns):
        h.update(f"{name}\x00{column.type}\x00{len(column)}\x00".encode())
        if pa.types.is_string(column.type) or pa.types.is_large_string(column.type):
            for value in column.to_pylist():
                data = value.encode("utf-8")
                h.update(len(data).to_bytes(8, "little") + data)
        else:
            h.update(np.ascontiguousarray(column.to_numpy(), dtype=column.type.to_pandas_dtype()).tobytes())
    return h.hexdigest()


def read_parquet(data: bytes) -> pa.Table:
    """The table in Parquet ``data``, read on this thread from an Arrow-owned copy (see above)."""
    owned = pa.allocate_buffer(len(data))
    memoryview(owned).cast("B")[:] = data
    with pq.ParquetFile(pa.BufferReader(owned)) as parquet:
        return parquet.read(use_threads=False)
