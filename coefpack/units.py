"""Unit suffixes of the raw-data contract and conversion to canonical units: the one unit table (ground floor).

A dimensional column name ends in its unit (``u_mps``, ``fly_mm``). The
contract fixes one canonical unit per required column; any other suffix of the
same dimension is converted on read (``u_kts`` -> ``u_mps``, ``leeway_rad`` ->
``leeway_deg``, ``fly_m`` -> ``fly_mm``). Every part reads units from here:
ingest (conversion), the pack writer and the sweep stage (``symbol`` for a
pack's ``units``), the VPP (knots). This module imports no part of coefpack.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Unit:
    suffix: str
    dimension: str
    to_si: float  # multiply a value in this unit by to_si to get SI
    symbol: str   # how a pack's ``units`` index writes it (``"m/s"`` for ``mps``)


UNITS: dict[str, Unit] = {u.suffix: u for u in (
    Unit("deg", "angle", math.pi / 180.0, "deg"),
    Unit("rad", "angle", 1.0, "rad"),
    Unit("mps", "speed", 1.0, "m/s"),
    Unit("kts", "speed", 1852.0 / 3600.0, "kn"),
    Unit("m", "length", 1.0, "m"),
    Unit("mm", "length", 1e-3, "mm"),
    Unit("m2", "area", 1.0, "m^2"),
    Unit("m3", "volume", 1.0, "m^3"),
    Unit("n", "force", 1.0, "N"),
    Unit("nm", "moment", 1.0, "N m"),
    Unit("kgm3", "density", 1.0, "kg/m^3"),
)}


#: Dimensionless suffixes kept as given (docs/raw-data.md): a percentage, and a value times 1000.
#: Not in UNITS: nothing converts to or from them, and a table column with them names no unit.
DIMENSIONLESS: dict[str, str] = {"pct": "%", "x1000": "1e-3"}


def unit_symbol(column: str) -> str:
    """The unit of ``column`` as a pack's ``units`` writes it (``"cd_x1000"`` -> ``"1e-3"``); ``"1"`` without one."""
    _, suffix = split_unit(column)
    if suffix in UNITS:
        return UNITS[suffix].symbol
    return DIMENSIONLESS.get(suffix, "1")


def split_unit(column: str) -> tuple[str, str | None]:
    """Split ``"u_mps"`` into ``("u", "mps")``; ``("cl", None)`` without a suffix."""
    stem, sep, suffix = column.rpartition("_")
    if sep and stem:
        return stem, suffix
    return column, None


def conversion_factor(source: str, target: str) -> float:
    """Factor that converts a value in unit ``source`` to unit ``target``.

    Raises ValueError when the units are unknown or of different dimensions.
    """
    a, b = UNITS.get(source), UNITS.get(target)
    if a is None or b is None:
        raise ValueError(f"unknown unit suffix '{source if a is None else target}'")
    if a.dimension != b.dimension:
        raise ValueError(f"'{source}' is a {a.dimension}, '{target}' a {b.dimension}")
    return a.to_si / b.to_si


def known_suffixes() -> str:
    return ", ".join(f"_{s}" for s in UNITS)
