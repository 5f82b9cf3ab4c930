"""Contract CSV files: UTF-8, comma separated, one header row, ``#`` comments.

Reading keeps the 1-based line number of every data row so that every later
error can name the file, the line and the column.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass

import numpy as np
import pandas as pd

from coefpack.units import UNITS, conversion_factor, known_suffixes, split_unit

from .errors import DataError


#: Largest magnitude a measured value may have, in SI, by the dimension of its
#: column's unit (``None``: no unit, a coefficient or normalized parameter).
#: Finite is not enough: 1e308 passes ``isfinite`` and then overflows the first
#: square of a fit (or its unit conversion, 1e308 m -> mm). Each bound is far
#: beyond any sailing yacht, tank or tunnel, so a cell beyond it is a unit or
#: typing slip: wind and boat speeds beyond Mach 3, a boat or sail longer than
#: 10 km, a force beyond 1 GN (a supertanker's resistance is ~10 MN), a
#: coefficient (force per q A) beyond a million.
MAX_MAGNITUDE_SI: dict[str | None, float] = {
    "angle": 4 * math.pi,        # two full turns
    "speed": 1000.0,
    "length": 1e4,
    "area": 1e6,
    "volume": 1e6,
    "force": 1e9,
    "moment": 1e11,
    "density": 1e5,
    None: 1e6,
}
#: Data rows a file may have: a wind-tunnel run has hundreds, a CFD matrix or
#: panel sweep thousands; beyond this a fit would take hours and gigabytes.
MAX_ROWS = 100_000


@dataclass(frozen=True)
class RawCsv:
    path: str
    header: tuple[str, ...]
    header_line: int
    rows: list[list[str]]
    lines: np.ndarray


def read_csv(path: str, data: bytes) -> RawCsv:
    """Split a contract CSV into header and string cells, with line numbers."""
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DataError(path, "not valid UTF-8 text", line=data[: exc.start].count(b"\n") + 1) from None
    if text.startswith("\ufeff"):
        text = text[1:]
    header, header_line, rows, lines = None, 0, [], []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = next(csv.reader(io.StringIO(line), skipinitialspace=True))
        cells = [c.strip() for c in cells]
        if header is None:
            header, header_line = tuple(cells), number
            seen = set()
            for i, name in enumerate(header):
                if not name:
                    raise DataError(path, f"header cell {i + 1} is empty", line=number)
                if name in seen:
                    raise DataError(path, "column appears twice in the header", line=number, column=name)
                seen.add(name)
            continue
        if len(cells) != len(header):
            raise DataError(path, f"{len(cells)} cells, the header has {len(header)}", line=number)
        if len(rows) == MAX_ROWS:  # stop reading here: memory stays bounded whatever follows
            raise DataError(path, f"more than {MAX_ROWS} data rows; split the file or thin the matrix",
                            line=number)
        rows.append(cells)
        lines.append(number)
    if header is None:
        raise DataError(path, "the file is empty: expected a header row and data rows")
    if not rows:
        raise DataError(path, "no data rows after the header", line=header_line)
    return RawCsv(path, header, header_line, rows, np.asarray(lines, dtype=np.int64))


class Columns:
    """Look up contract columns in a :class:`RawCsv`, converting units to canonical."""

    def __init__(self, raw: RawCsv):
        self.raw = raw
        self._by_name = {name: i for i, name in enumerate(raw.header)}
        self._by_stem: dict[str, list[str]] = {}
        for name in raw.header:
            stem, suffix = split_unit(name)
            self._by_stem.setdefault(stem, []).append(name)

    def has(self, canonical: str) -> bool:
        return self.find(canonical, required=False) is not None

    def find(self, canonical: str, required: bool = True) -> str | None:
        """The header name that holds ``canonical`` (possibly in another unit)."""
        if canonical in self._by_name:
            return canonical
        stem, unit = split_unit(canonical)
        if unit in UNITS:
            candidates = [n for n in self._by_stem.get(stem, []) if n != canonical]
            for name in candidates:
                _, suffix = split_unit(name)
                if suffix in UNITS and UNITS[suffix].dimension == UNITS[unit].dimension:
                    return name
            if candidates:
                name = candidates[0]
                _, suffix = split_unit(name)
                raise DataError(self.raw.path,
                                f"unknown unit suffix '_{suffix}' for {stem} (expected {canonical} or "
                                f"another {UNITS[unit].dimension} unit; known suffixes: {known_suffixes()})",
                                line=self.raw.header_line, column=name)
        if required:
            raise DataError(self.raw.path, f"required column '{canonical}' is missing "
                            f"(header: {', '.join(self.raw.header)})", line=self.raw.header_line)
        return None

    def text(self, name: str) -> np.ndarray:
        i = self._by_name[name]
        return np.array([row[i] for row in self.raw.rows], dtype=object)

    def numeric(self, canonical: str, required: bool = True) -> np.ndarray | None:
        """Finite float values of a column in its canonical unit, or an error at the first bad cell."""
        name = self.find(canonical, required)
        if name is None:
            return None
        cells = self.text(name)
        values = pd.to_numeric(pd.Series(cells), errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(values)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            cell = cells[row]
            if cell == "":
                what = "empty cell"
            elif cell.lower() in ("nan", "-nan", "+nan"):
                what = "NaN"
            elif cell.lower().lstrip("+-") in ("inf", "infinity"):
                what = "infinite value"
            else:
                what = f"'{cell}' is not a number"
            raise DataError(self.raw.path, f"{what}; expected a finite number", line=int(self.raw.lines[row]),
                            column=name)
        _, unit = split_unit(canonical)
        _, suffix = split_unit(name)
        self._refuse_absurd(name, cells, values, suffix)
        if name != canonical:
            values = values * conversion_factor(suffix, unit)
        return values

    def _refuse_absurd(self, name: str, cells: np.ndarray, values: np.ndarray, suffix: str | None) -> None:
        unit = UNITS.get(suffix)
        dimension = unit.dimension if unit else None
        limit = MAX_MAGNITUDE_SI[dimension]
        bad = np.abs(values) * (unit.to_si if unit else 1.0) > limit
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            shown = f"{limit / unit.to_si:g} {suffix}" if unit else f"{limit:g}"
            raise DataError(self.raw.path, f"{cells[row]} is beyond {shown}, more than any "
                            f"{dimension or 'coefficient'} of a sailing campaign can be (a unit or typing slip?)",
                            line=int(self.raw.lines[row]), column=name)

    def boolean(self, name: str) -> np.ndarray | None:
        if name not in self._by_name:
            return None
        cells = self.text(name)
        lowered = np.char.lower(cells.astype(str))
        ok = np.isin(lowered, ("true", "false"))
        if not ok.all():
            row = int(np.flatnonzero(~ok)[0])
            raise DataError(self.raw.path, f"'{cells[row]}' is not true or false", line=int(self.raw.lines[row]),
                            column=name)
        return lowered == "true"

    def identifiers(self, name: str, required: bool) -> np.ndarray | None:
        """Non-empty text identifiers, unique within the file."""
        if name not in self._by_name:
            if required:
                raise DataError(self.raw.path, f"required column '{name}' is missing", line=self.raw.header_line)
            return None
        cells = self.text(name)
        empty = cells == ""
        if empty.any():
            row = int(np.flatnonzero(empty)[0])
            raise DataError(self.raw.path, "empty cell; expected an identifier", line=int(self.raw.lines[row]),
                            column=name)
        first: dict[str, int] = {}
        for row, value in enumerate(cells):
            if value in first:
                raise DataError(self.raw.path, f"duplicate {name} '{value}' (first on line "
                                f"{int(self.raw.lines[first[value]])})", line=int(self.raw.lines[row]), column=name)
            first[value] = row
        return cells

    def require_positive(self, canonical: str, values: np.ndarray) -> None:
        bad = values <= 0
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise DataError(self.raw.path, f"{values[row]:g} must be positive",
                            line=int(self.raw.lines[row]), column=self.find(canonical))

    def require_range(self, canonical: str, values: np.ndarray, lo: float, hi: float, what: str) -> None:
        """Refuse values outside ``[lo, hi]``, naming the first such cell (``what`` says why the range)."""
        bad = (values < lo) | (values > hi)
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise DataError(self.raw.path, f"{values[row]:g} is outside [{lo:g}, {hi:g}] ({what})",
                            line=int(self.raw.lines[row]), column=self.find(canonical))

    def extra(self, used: set[str]) -> dict[str, np.ndarray]:
        """Columns the contract does not name: kept as text, ignored by the fits."""
        return {name: self.text(name) for name in self.raw.header if name not in used}
