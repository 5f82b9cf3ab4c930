"""File formatting of the synthetic campaign: CSV cells, JSON truth files, text with fixed line endings.

Every writer of :mod:`coefpack.synthetic` goes through these, which is what
makes a regenerated campaign byte-identical (``%.6g`` in CSV, 10 significant
digits in JSON, ``\\n`` line endings, sorted keys).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np


def fmt(x) -> str:
    """A CSV cell: strings verbatim, bools as true/false, numbers as %.6g."""
    if isinstance(x, str):
        return x
    if isinstance(x, (bool, np.bool_)):
        return "true" if x else "false"
    v = float(x)
    if not math.isfinite(v):
        raise ValueError("non-finite value in synthetic data")
    s = "%.6g" % v
    return "0" if s == "-0" else s


def _round(x):
    """JSON-ready copy: numpy -> python, floats to 10 significant digits."""
    if isinstance(x, dict):
        return {str(k): _round(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_round(v) for v in x]
    if isinstance(x, np.ndarray):
        return _round(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if not math.isfinite(v):
            raise ValueError("non-finite value in truth")
        return float("%.10g" % v) + 0.0
    return x


def write_json(path: Path, doc: dict) -> None:
    """Sorted keys, one-space indent, floats to 10 significant digits: the same bytes on every run."""
    write_text(path, json.dumps(_round(doc), sort_keys=True, indent=1, allow_nan=False) + "\n")


def write_text(path: Path, text: str) -> None:
    """``text`` with ``\\n`` line endings whatever the platform, parents made."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8", newline="\n") as f:
        f.write(text)
