"""Sail-plan geometry, one import for both halves: :mod:`coefpack.panel.sections` (reading,
validation, twist, reference planforms) and :mod:`coefpack.panel.lattice` (the vortex-ring
lattice built on them)."""

from .lattice import (Lattice, build_lattice, check_intersections, collocation_normals,  # noqa: F401
                      cosine_spacing, ring_collocation, span_collocation_fraction, stations,
                      surface_grid)
from .sections import (MIN_CHORD_M, SECTION_COLUMNS, Sections, Surface, elliptic_wing_sections,  # noqa: F401
                       make_surface, read_sections_csv, reflected, rotate,
                       sections_from_frame, twist_fraction, twisted, wing_sections)
