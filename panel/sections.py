"""Sail-plan sections: reading, validation, twist, reflections and reference planforms.

A *surface* (``main``, ``jib`` ...) is a list of sections ordered foot to head,
each a leading-edge point, a chord length, a chord direction and a camber
ratio (docs/raw-data.md, ``geometry/sailplan.csv``). Between two sections the
leading edge, the chord length and the incidence vary **linearly**: the chord
direction is interpolated along the great circle between the two section
directions (angle linear in the span parameter), so a sail twisted by 20 deg
between two sections is twisted by 10 deg half-way. A ruled surface lofted
between the leading and the trailing edges would give a twist distribution
that lags on a tapered sail (the long foot chord dominates the interpolated
chord vector); it is available as ``interpolation="ruled"`` only to show the
difference.

The vortex lattice built on them is :mod:`coefpack.panel.lattice`.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, replace

import numpy as np

from coefpack.errors import DataError

SECTION_COLUMNS = ("surface", "x_le_m", "y_le_m", "z_le_m", "x_te_m", "y_te_m", "z_te_m")
# Chords shorter than this are "zero" (m); a sail section is never below a few cm.
MIN_CHORD_M = 1e-4


@dataclass(frozen=True)
class Surface:
    """One lifting surface as its sections, foot to head.

    Attributes
    ----------
    name : str
        Surface name from the ``surface`` column.
    le_m : (k, 3) ndarray
        Leading-edge points (m), boat axes.
    chord_m : (k,) ndarray
        Chord lengths (m).
    direction : (k, 3) ndarray
        Unit chord vectors, leading edge to trailing edge.
    camber : (k,) ndarray
        Maximum camber / chord, positive towards ``direction x luff`` (port,
        i.e. leeward under the contract's wind from starboard).
    lines : tuple of int or None
        1-based source line of each section, for error messages.
    """

    name: str
    le_m: np.ndarray
    chord_m: np.ndarray
    direction: np.ndarray
    camber: np.ndarray
    lines: tuple = ()

    @property
    def te_m(self) -> np.ndarray:
        """Trailing-edge points (m)."""
        return self.le_m + self.chord_m[:, None] * self.direction

    def line(self, k: int):
        """Source line of section ``k`` (None when unknown)."""
        return self.lines[k] if self.lines else None


@dataclass(frozen=True)
class Sections:
    """All the surfaces of one sail plan and the file they came from."""

    path: str
    surfaces: tuple

    def surface(self, name: str) -> Surface:
        for s in self.surfaces:
            if s.name == name:
                return s
        raise KeyError(name)


# --------------------------------------------------------------------------- #
# Reading and validating sections
# --------------------------------------------------------------------------- #
def sections_from_frame(frame, path: str, lines=None) -> Sections:
    """Validate a sections table and split it into surfaces.

    Parameters
    ----------
    frame : pandas.DataFrame
        Columns of the contract (``surface, x_le_m ... z_te_m``, optional
        ``camber``), rows foot to head per surface.
    path : str
        File the table came from (named in every error).
    lines : sequence of int, optional
        1-based source line of each row. If omitted, ``frame.attrs["lines"]``
        or a ``line`` column is used when present.

    Raises
    ------
    DataError
        Missing column, non-finite value, fewer than two sections, zero chord,
        sections out of foot-to-head order.
    """
    if lines is None:
        if "lines" in getattr(frame, "attrs", {}):
            lines = list(frame.attrs["lines"])
        elif "line" in frame.columns:
            lines = [int(v) for v in frame["line"]]
    lines = [int(v) for v in lines] if lines is not None else None
    for col in SECTION_COLUMNS:
        if col not in frame.columns:
            raise DataError(path, f"missing required column '{col}'", column=col)
    has_camber = "camber" in frame.columns
    names = [str(v) for v in frame["surface"]]
    coords = {}
    for col in SECTION_COLUMNS[1:] + (("camber",) if has_camber else ()):
        values = np.asarray(frame[col], dtype=float)
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            r = int(bad[0])
            raise DataError(path, f"empty or non-finite value in '{col}'",
                            line=lines[r] if lines else None, column=col)
        coords[col] = values
    order = list(dict.fromkeys(names))  # surfaces in order of first appearance
    surfaces = []
    for name in order:
        rows = [r for r, n in enumerate(names) if n == name]
        surf_lines = tuple(lines[r] for r in rows) if lines else ()
        le = np.column_stack([coords[c][rows] for c in ("x_le_m", "y_le_m", "z_le_m")])
        te = np.column_stack([coords[c][rows] for c in ("x_te_m", "y_te_m", "z_te_m")])
        camber = coords["camber"][rows] if has_camber else np.zeros(len(rows))
        surfaces.append(make_surface(name, le, te, camber, path, surf_lines))
    return Sections(path=str(path), surfaces=tuple(surfaces))


def make_surface(name, le_m, te_m, camber, path, lines=()) -> Surface:
    """Build a validated :class:`Surface` from leading- and trailing-edge points (m)."""
    le_m = np.asarray(le_m, dtype=float)
    te_m = np.asarray(te_m, dtype=float)
    camber = np.asarray(camber, dtype=float)
    line = (lambda k: lines[k]) if lines else (lambda k: None)
    if len(le_m) < 2:
        raise DataError(path, f"surface '{name}' has {len(le_m)} section(s); a lifting surface "
                        "needs at least two (foot and head)", line=line(0) if len(le_m) else None)
    for label, values in (("leading edge", le_m), ("trailing edge", te_m), ("camber", camber)):
        bad = np.flatnonzero(~np.all(np.isfinite(values.reshape(len(values), -1)), axis=1))
        if bad.size:
            raise DataError(path, f"surface '{name}': section {bad[0] + 1} has a non-finite {label}",
                            line=line(int(bad[0])))
    chord_vec = te_m - le_m
    chord = np.linalg.norm(chord_vec, axis=1)
    # A pointed head or foot (an elliptic tip) is a section of zero chord at an end; it takes
    # its neighbour's chord direction. Inside the surface a zero chord would pinch it in two.
    for k in np.flatnonzero(chord[1:-1] < MIN_CHORD_M) + 1:
        raise DataError(path, f"surface '{name}': section {k + 1} has zero chord "
                        f"({chord[k]:.3g} m between leading and trailing edge); only the foot or "
                        "the head may end in a point", line=line(k))
    if len(chord) and np.all(chord < MIN_CHORD_M):
        raise DataError(path, f"surface '{name}' has no section with a chord", line=line(0))
    dz = np.diff(le_m[:, 2])
    for k in np.flatnonzero(dz <= 0.0):
        raise DataError(path, f"surface '{name}': sections must be ordered foot to head "
                        f"(z_le_m increasing), but section {k + 2} is at z_le_m = "
                        f"{le_m[k + 1, 2]:.4g} m after {le_m[k, 2]:.4g} m", line=line(k + 1),
                        column="z_le_m")
    for k in np.flatnonzero(np.abs(camber) >= 0.5):
        raise DataError(path, f"surface '{name}': camber {camber[k]:.3g} is not a camber ratio "
                        "(|camber| < 0.5 expected)", line=line(k), column="camber")
    pointed = chord < MIN_CHORD_M
    direction = chord_vec / np.where(pointed, 1.0, chord)[:, None]
    if pointed[0]:
        direction[0] = direction[1]
    if pointed[-1]:
        direction[-1] = direction[-2]
    chord = np.where(pointed, 0.0, chord)
    return Surface(name=str(name), le_m=le_m, chord_m=chord, direction=direction,
                   camber=camber, lines=tuple(lines))


def read_sections_csv(path) -> Sections:
    """Read ``geometry/sailplan.csv`` (contract format), keeping each row's source line.

    ``#`` comment lines and blank lines are skipped; coordinates may be given
    in ``_mm`` instead of ``_m`` and are converted.
    """
    path = str(path)
    with open(path, newline="", encoding="utf-8") as fh:
        raw = fh.read().splitlines()
    body, lines = [], []
    for number, text in enumerate(raw, start=1):
        if not text.strip() or text.lstrip().startswith("#"):
            continue
        body.append(text)
        lines.append(number)
    if not body:
        raise DataError(path, "no header row")
    rows = list(csv.reader(body))
    header = [h.strip() for h in rows[0]]
    twice = next((h for k, h in enumerate(header) if h in header[:k]), None)
    if twice is not None:
        raise DataError(path, "this column is named twice in the header", line=lines[0], column=twice)
    data = rows[1:]
    for r, row in enumerate(data):
        if len(row) != len(header):
            raise DataError(path, f"{len(row)} fields, header has {len(header)}", line=lines[r + 1])
    frame = _Columns((name, [row[k] for row in data]) for k, name in enumerate(header))
    for col in list(frame.columns):
        if col.endswith("_mm"):
            frame[col[:-3] + "_m"] = _to_float(frame.pop(col), path, col, lines[1:]) / 1000.0
    for col in SECTION_COLUMNS[1:] + ("camber",):
        if col in frame.columns:
            frame[col] = _to_float(frame[col], path, col, lines[1:])
    return sections_from_frame(frame, path, lines=lines[1:])


class _Columns(dict):
    """A CSV table as ``{column: values}`` with the ``columns`` that :func:`sections_from_frame`
    reads of a DataFrame: reading a sail plan this way spares the CLI pandas' import (~0.4 s)."""

    @property
    def columns(self) -> list:
        return list(self)


def _to_float(series, path, col, lines):
    out = np.empty(len(series))
    for r, v in enumerate(series):
        try:
            out[r] = float(v)
        except ValueError:
            raise DataError(path, f"'{v}' is not a number", line=lines[r], column=col) from None
    return out


# --------------------------------------------------------------------------- #
# Twist
# --------------------------------------------------------------------------- #
def rotate(vectors, axis, angle_rad):
    """Rotate ``vectors`` (..., 3) about unit ``axis`` (..., 3) by ``angle_rad`` (Rodrigues)."""
    vectors = np.asarray(vectors, dtype=float)
    axis = np.broadcast_to(axis, vectors.shape)
    c, s = np.cos(angle_rad)[..., None], np.sin(angle_rad)[..., None]
    dot = np.sum(axis * vectors, axis=-1, keepdims=True)
    return vectors * c + np.cross(axis, vectors) * s + axis * dot * (1.0 - c)


def twist_fraction(surface: Surface) -> np.ndarray:
    """Each section's height fraction, 0 at the foot and 1 at the head.

    The same coordinate the lattice stations use (:func:`stations`), so a twist
    linear in it is linear on the lattice too. On a straight luff it is the
    fraction of the luff length.
    """
    z = surface.le_m[:, 2]
    return (z - z[0]) / (z[-1] - z[0])


def twisted(sections: Sections, twist_deg: float) -> Sections:
    """Twist every surface linearly in incidence, foot 0 to head ``twist_deg`` less.

    Each section is rotated about the vertical through its own leading edge by
    ``-twist_deg * eta`` (``eta`` its height fraction, 0 at the foot and 1 at
    the head). The onset flow is horizontal, so a horizontal section
    loses exactly ``twist_deg * eta`` of incidence whatever the rake of its
    luff (a rotation about a raked forestay would change the incidence by less,
    and tilt the chord out of the horizontal). Positive ``twist_deg`` is more
    twist, as sailors say. Because the incidence is interpolated linearly
    between sections, the lattice twist is then exactly linear from foot to
    head.
    """
    out = []
    z = np.array([0.0, 0.0, 1.0])
    for s in sections.surfaces:
        angle = -np.radians(twist_deg) * twist_fraction(s)
        out.append(replace(s, direction=rotate(s.direction, z, angle)))
    return replace(sections, surfaces=tuple(out))


def reflected(sections: Sections, axis: str, plane_m: float = 0.0) -> Sections:
    """The sail plan reflected in the plane ``y = plane_m`` (``axis="y"``) or ``z = plane_m`` ("z").

    A reflection in ``y`` swaps port and starboard: the camber changes side, so
    its sign (positive along ``chord x luff``) flips. A reflection in ``z``
    turns the surfaces upside down; their sections are re-ordered foot to head.
    """
    k = {"y": 1, "z": 2}[axis]
    out = []
    for s in sections.surfaces:
        le, d = s.le_m.copy(), s.direction.copy()
        le[:, k] = 2.0 * plane_m - le[:, k]
        d[:, k] = -d[:, k]
        camber = -s.camber if axis == "y" else s.camber
        order = slice(None, None, -1) if axis == "z" else slice(None)
        lines = tuple(s.lines[order]) if s.lines else ()
        out.append(replace(s, le_m=le[order], direction=d[order], chord_m=s.chord_m[order],
                           camber=camber[order], lines=lines))
    return replace(sections, surfaces=tuple(out))


# --------------------------------------------------------------------------- #
# Reference planforms (validation, benchmarks)
# --------------------------------------------------------------------------- #
def wing_sections(span_m: float, root_chord_m: float, tip_chord_m: float | None = None,
                  washout_deg: float = 0.0, half: bool = False, name: str = "wing",
                  path: str = "<wing>") -> Sections:
    """A straight tapered wing standing on its span like a sail (span along z).

    The quarter-chord line is the z axis (unswept); at zero incidence the chord
    points along -x, so the onset angle ``awa_deg`` is the root angle of
    attack and the lift points to port (+y). Incidence falls linearly with
    ``|z|`` to ``washout_deg`` less at the tips, each section rotated about its
    leading edge.

    Parameters
    ----------
    span_m : float
        Tip-to-tip span (m); with ``half`` only ``z >= 0`` is built.
    root_chord_m, tip_chord_m : float
        Chords (m); ``tip_chord_m`` defaults to the root chord (rectangular).
    washout_deg : float
        Incidence reduction at the tips (deg).
    half : bool
        Build the half wing ``0 <= z <= span/2`` (for an image plane at z = 0).
    """
    tip_chord_m = root_chord_m if tip_chord_m is None else tip_chord_m
    eta = np.array([0.0, 1.0]) if half else np.array([-1.0, 0.0, 1.0])
    if not half and washout_deg == 0.0 and tip_chord_m == root_chord_m:
        eta = np.array([-1.0, 1.0])
    chord = root_chord_m + np.abs(eta) * (tip_chord_m - root_chord_m)
    t = np.radians(washout_deg) * np.abs(eta)
    le = np.column_stack([0.25 * chord * np.cos(t), -0.25 * chord * np.sin(t), 0.5 * span_m * eta])
    te = le + chord[:, None] * np.column_stack([-np.cos(t), np.sin(t), np.zeros_like(t)])
    surf = make_surface(name, le, te, np.zeros(len(eta)), path)
    return Sections(path=path, surfaces=(surf,))


def elliptic_wing_sections(span_m: float, root_chord_m: float, n_sections: int = 81,
                           tip_fraction: float = 0.01, path: str = "<elliptic wing>") -> Sections:
    """An unswept elliptic wing (span along z), chord ``c0 sqrt(1 - (2z/b)^2)``.

    Sections sit at cosine stations so the ellipse is followed closely near the
    tips; the tip sections keep ``tip_fraction`` of the root chord because a
    section of zero chord is refused.
    """
    theta = np.linspace(np.pi, 0.0, n_sections)
    eta = np.cos(theta)
    chord = root_chord_m * np.maximum(np.sin(theta), tip_fraction)
    le = np.column_stack([0.25 * chord, np.zeros_like(eta), 0.5 * span_m * eta])
    te = le - np.column_stack([chord, np.zeros_like(eta), np.zeros_like(eta)])
    surf = make_surface("wing", le, te, np.zeros(n_sections), path)
    return Sections(path=path, surfaces=(surf,))
