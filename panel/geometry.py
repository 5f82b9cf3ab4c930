"""Sail-plan geometry, one import for both halves: :mod:`coefpack.panel.sections` (reading,
validation, twist, reference planforms) and the lattices built on them, of every kind
(:data:`LATTICES`: :mod:`coefpack.panel.lattice`'s vortex rings, :mod:`coefpack.panel.horseshoe`'s
peers' horseshoes)."""

from __future__ import annotations

from functools import partial

from .horseshoe import build_horseshoe_lattice
from .lattice import (Lattice, build_ring_lattice, check_intersections, collocation_normals,  # noqa: F401
                      cosine_spacing, ring_collocation, span_collocation_fraction, stations,
                      surface_grid)
from .sections import (MIN_CHORD_M, SECTION_COLUMNS, Sections, Surface, elliptic_wing_sections,  # noqa: F401
                       make_surface, read_sections_csv, reflected, rotate,
                       sections_from_frame, twist_fraction, twisted, wing_sections)

# The lattice kinds (issue 18 item 1): "ring" is Katz & Plotkin's vortex rings on the surface,
# "horseshoe" AeroSandbox's VortexLatticeMethod, "planar" AVL's horseshoes on flat chord lines.
LATTICES = {"ring": build_ring_lattice, "horseshoe": build_horseshoe_lattice,
            "planar": partial(build_horseshoe_lattice, planar=True)}


def build_lattice(sections: Sections, n_chord: int = 10, n_span: int = 40,
                  interpolation: str = "linear", kind: str = "ring") -> Lattice:
    """Mesh every surface of ``sections`` into a vortex lattice.

    Parameters
    ----------
    sections : Sections
        Validated surfaces.
    n_chord, n_span : int
        Panels chordwise and spanwise on each surface (cosine spaced).
    interpolation : {"linear", "ruled"}
        Between sections: leading edge, chord and incidence linear (default),
        or a ruled surface between the edges (only to compare).
    kind : {"ring", "horseshoe", "planar"}
        Vortex rings on the surface (default, :mod:`coefpack.panel.lattice`), or the
        peers' horseshoes: AeroSandbox's on the surface, AVL's on flat chord lines
        (:mod:`coefpack.panel.horseshoe`).
    """
    if n_chord < 1 or n_span < 1:
        raise ValueError("n_chord and n_span must be at least 1")
    if kind not in LATTICES:
        raise ValueError(f"lattice must be one of {sorted(LATTICES)}, not {kind!r}")
    check_intersections(sections, interpolation)
    return LATTICES[kind](sections, n_chord, n_span, interpolation)
