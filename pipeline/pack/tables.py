"""Deterministic Parquet for the pack's tables, and a content hash independent of Parquet.

Parquet files embed the version of the library that wrote them (``created_by``)
and pandas adds its own metadata; we write through pyarrow without pandas
metadata, with fixed writer options, and pin pyarrow in the lock file. Because a
file hash alone would change with any pyarrow upgrade, the manifest also holds a
hash of the table *contents* (column names, types and values), which does not.
"""

from __future__ import annotations

import hashlib

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

_WRITE_OPTIONS = dict(compression="zstd", compression_level=9, use_dictionary=False,
                      write_statistics=False, data_page_version="2.0", version="2.6")


def to_arrow(frame: pd.DataFrame) -> pa.Table:
    """Arrow table of ``frame``: text columns as strings, numbers as float64 or int64."""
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


def parquet_bytes(frame: pd.DataFrame) -> bytes:
    # An Arrow buffer, not a Python file object: Arrow threads writing through a Python object
    # take the GIL, and one caught doing so at interpreter exit aborts the process (status 134).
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
    # One thread, no pre-buffering and an Arrow-owned copy of the bytes: the reader otherwise
    # finishes on Arrow's pool, whose last reference to a Python buffer needs the GIL; at
    # interpreter exit that aborts the process ("terminate called without an active
    # exception", status 134). Our tables are small, so threads and pre-buffering buy nothing.
    owned = pa.BufferOutputStream()
    owned.write(data)
    return pq.read_table(pa.BufferReader(owned.getvalue()), use_threads=False, pre_buffer=False)
