"""The vortex-ring lattice built on sail-plan sections (:mod:`coefpack.panel.sections`).

Between two sections the leading edge, the chord length and the incidence vary
linearly (the chord direction along the great circle), see :func:`stations`.

The lattice is Katz & Plotkin's vortex-ring lattice (sec. 12.3): cosine
spacing chordwise and spanwise, ring leading segments on the panel quarter
chord, collocation points at the three-quarter chord. The last ring of each
strip ends on the trailing edge, where the wake starts; the solver attaches a
semi-infinite trailing leg to each trailing-edge node along the free stream.
Equivalently, each strip's horseshoe legs follow the surface to the trailing
edge and only then the free stream: legs run along the free stream straight
from each quarter chord would pass above the panels behind and overpredict
the lift by ~4 % at 4 deg.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from coefpack.errors import DataError

from .sections import MIN_CHORD_M, Sections, Surface

# --------------------------------------------------------------------------- #
# Lattice
# --------------------------------------------------------------------------- #
class Incidence:
    """A sparse (rows x columns) matrix of a few entries per row, ``@`` a dense array only.

    The filament and leg strengths are differences of two ring circulations (or a
    horseshoe's own); numpy alone forms them, sparing the command line scipy.sparse's
    import (0.2 s, docs/panel.md). Entries are kept sorted by row, then column, with
    duplicates summed, and each row is summed in that order from zero: the sums of
    ``scipy.sparse.csr_matrix``'s product, bit for bit.
    """

    def __init__(self, values, rows, cols, shape):
        rows, cols = np.asarray(rows, dtype=np.intp), np.asarray(cols, dtype=np.intp)
        key, where = np.unique(rows * shape[1] + cols, return_inverse=True)     # sorted, row-major
        summed = np.zeros(len(key))
        np.add.at(summed, where, np.asarray(values, dtype=float))
        self.shape = (int(shape[0]), int(shape[1]))
        self.rows, self.cols, self.values = key // shape[1], key % shape[1], summed

    @classmethod
    def identity(cls, n: int) -> "Incidence":
        return cls(np.ones(n), np.arange(n), np.arange(n), (n, n))

    def __matmul__(self, x):
        x = np.asarray(x, dtype=float)
        if x.shape[0] != self.shape[1]:
            raise ValueError(f"incidence of shape {self.shape} @ array of shape {x.shape}")
        out = np.zeros((self.shape[0],) + x.shape[1:])
        np.add.at(out, self.rows, self.values.reshape((-1,) + (1,) * (x.ndim - 1)) * x[self.cols])
        return out

    def toarray(self) -> np.ndarray:
        """The dense matrix (tests, small lattices)."""
        out = np.zeros(self.shape)
        out[self.rows, self.cols] = self.values
        return out


def cosine_spacing(n: int) -> np.ndarray:
    """``n + 1`` points on [0, 1] clustered at both ends (full cosine)."""
    return 0.5 * (1.0 - np.cos(np.pi * np.arange(n + 1) / n))


def span_collocation_fraction(n: int) -> np.ndarray:
    """Where, as a fraction of each strip's width, the cosine mid-angle of strip ``j`` lies."""
    eta = cosine_spacing(n)
    mid = 0.5 * (1.0 - np.cos(np.pi * (np.arange(n) + 0.5) / n))
    return (mid - eta[:-1]) / (eta[1:] - eta[:-1])


def _slerp(u0, u1, t):
    """Unit vectors at fraction ``t`` along the great circle from ``u0`` to ``u1``."""
    dot = np.clip(np.sum(u0 * u1, axis=-1), -1.0, 1.0)
    omega = np.arccos(dot)[..., None]
    t = t[..., None]
    small = omega < 1e-9
    safe = np.where(small, 1.0, np.sin(omega))
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * omega) / safe)
    w1 = np.where(small, t, np.sin(t * omega) / safe)
    u = w0 * u0 + w1 * u1
    return u / np.linalg.norm(u, axis=-1, keepdims=True)


def stations(surface: Surface, eta, interpolation: str = "linear"):
    """Leading edge (m), chord vector (m), camber and camber normal at span fractions ``eta``.

    ``eta`` is the height of the leading edge as a fraction of the surface's,
    foot (0) to head (1). Sections are horizontal slices ordered by that
    height, and a twist (a rotation about each leading edge) leaves it alone,
    so a twisted sail keeps the lattice stations of the untwisted one.
    """
    z = surface.le_m[:, 2]
    s = (z - z[0]) / (z[-1] - z[0])
    k = np.clip(np.searchsorted(s, eta, side="right") - 1, 0, len(s) - 2)
    t = (eta - s[k]) / (s[k + 1] - s[k])
    le = surface.le_m[k] + t[:, None] * (surface.le_m[k + 1] - surface.le_m[k])
    u = _slerp(surface.direction[k], surface.direction[k + 1], t)
    if interpolation == "linear":
        chord = surface.chord_m[k] + t * (surface.chord_m[k + 1] - surface.chord_m[k])
        chord_vec = chord[:, None] * u
    elif interpolation == "ruled":
        te = surface.te_m
        chord_vec = te[k] + t[:, None] * (te[k + 1] - te[k]) - le
        norm = np.linalg.norm(chord_vec, axis=1, keepdims=True)
        u = np.where(norm > MIN_CHORD_M, chord_vec / np.maximum(norm, MIN_CHORD_M), u)
    else:
        raise ValueError(f"interpolation must be 'linear' or 'ruled', not {interpolation!r}")
    camber = surface.camber[k] + t * (surface.camber[k + 1] - surface.camber[k])
    # The camber lies in the section's horizontal plane, to the side of ``chord x luff``:
    # sections are horizontal slices, and a normal tilted with the quarter-chord line (as
    # ``chord x luff`` itself is on a tapered sail) would dip the foot below its own height.
    # From the unit chord direction, so that a pointed tip (zero chord) keeps a camber normal.
    n_c = np.cross(u, [0.0, 0.0, 1.0])
    n_c /= np.linalg.norm(n_c, axis=1, keepdims=True)
    return le, chord_vec, camber, n_c


@dataclass(frozen=True)
class Lattice:
    """Vortex-ring lattice of one or more surfaces.

    Panels are numbered surface by surface, chordwise row ``i`` (leading edge
    first) then spanwise strip ``j`` (foot first): ``p = offset + i * n_span + j``.

    Attributes
    ----------
    names : tuple of str
        Surface names.
    n_chord, n_span : int
        Panels chordwise and spanwise per surface.
    grid_m : tuple of (n_chord+1, n_span+1, 3) ndarrays
        Panel corner points (m), cambered, per surface.
    collocation_m, normal : (n, 3) ndarrays
        Three-quarter-chord collocation points (m) and unit normals.
    panel_area_m2 : (n,) ndarray
        Planform area of each panel (camber removed), m^2.
    seg_a_m, seg_b_m : (s, 3) ndarrays
        Bound (on-surface) vortex filaments of the rings, each shared by at
        most two rings (m).
    seg_incidence : Incidence (s, n)
        Filament strength = ``seg_incidence @ gamma``.
    seg_spanwise : (s,) bool ndarray
        True for filaments running spanwise (the rings' bound legs).
    seg_strip : (s,) int ndarray
        Global strip number a filament's force is booked to (chordwise
        filaments between two strips are split half-half, see ``seg_strip2``).
    te_m : (t, 3) ndarray
        Trailing-edge nodes where the semi-infinite legs start (m).
    leg_incidence : Incidence (t, n)
        Leg strength = ``leg_incidence @ gamma``.
    te_strip_nodes : (n_strips, 2) int ndarray
        The two trailing-edge nodes of each strip.
    te_panel : (n_strips,) int ndarray
        The trailing-edge panel of each strip (its ring strength is the strip
        circulation).
    strip_surface : (n_strips,) int ndarray
        Surface index of each strip.
    strip_mid_m, strip_width_m, strip_chord_m : ndarrays
        Quarter-chord midpoint (m), quarter-chord width (m) and mean chord (m)
        of each strip.
    """

    names: tuple
    n_chord: int
    n_span: int
    grid_m: tuple
    collocation_m: np.ndarray
    normal: np.ndarray
    panel_area_m2: np.ndarray
    seg_a_m: np.ndarray
    seg_b_m: np.ndarray
    seg_incidence: Incidence
    seg_spanwise: np.ndarray
    seg_strip: np.ndarray
    seg_strip2: np.ndarray
    te_m: np.ndarray
    leg_incidence: Incidence
    te_strip_nodes: np.ndarray
    te_panel: np.ndarray
    strip_surface: np.ndarray
    strip_mid_m: np.ndarray
    strip_width_m: np.ndarray
    strip_chord_m: np.ndarray
    station_incidence: dict = field(default_factory=dict)
    path: str = ""
    section_lines: tuple = ()
    kind: str = "ring"
    legs_m: np.ndarray | None = None
    legs_incidence: Incidence | None = None

    @property
    def horseshoe(self) -> bool:
        """Horseshoe vortices (AeroSandbox's on the surface, or AVL's planar ones), not rings."""
        return self.kind in ("horseshoe", "planar")

    def strip_circulation(self, gamma) -> np.ndarray:
        """Circulation (m^2/s) each strip sheds into the wake: its trailing-edge ring's, or the
        sum of its horseshoes'."""
        gamma = np.asarray(gamma)
        if not self.horseshoe:
            return gamma[self.te_panel]
        g = gamma.reshape((len(self.names), self.n_chord, self.n_span) + gamma.shape[1:])
        return g.sum(axis=1).reshape((-1,) + gamma.shape[1:])

    def trace_elements(self):
        """``(pairs, panel, fraction, surface)`` of the wake's elements (the Trefftz-plane
        sum): the two semi-infinite legs (rows of ``legs_m``) bounding each, the
        panel whose circulation it carries, where between its legs the downwash is taken (the
        collocation points' spanwise fraction) and its surface. Ring lattice: one element per
        strip; horseshoes: one per panel."""
        if not self.horseshoe:
            return (self.te_strip_nodes, self.te_panel,
                    np.tile(span_collocation_fraction(self.n_span), len(self.names)), self.strip_surface)
        nodes = np.arange(len(self.names) * self.n_chord * (self.n_span + 1)).reshape(-1, self.n_span + 1)
        pairs = np.column_stack([nodes[:, :-1].ravel(), nodes[:, 1:].ravel()])
        return pairs, np.arange(self.n_panels), np.full(self.n_panels, 0.5), self.panel_surface

    @property
    def n_panels(self) -> int:
        return len(self.collocation_m)

    @property
    def panel_surface(self) -> np.ndarray:
        """Surface index of every panel."""
        per = self.n_chord * self.n_span
        return np.repeat(np.arange(len(self.names)), per)

    def surface_area_m2(self) -> np.ndarray:
        """Planform area of each surface (m^2)."""
        return np.bincount(self.panel_surface, weights=self.panel_area_m2, minlength=len(self.names))

    @property
    def ring_grid_m(self) -> tuple:
        """Ring corners of each surface (m): the panels' quarter chords, last row on the trailing edge."""
        out = []
        for grid in self.grid_m:
            q = grid.copy()
            q[:-1] = grid[:-1] + 0.25 * (grid[1:] - grid[:-1])
            out.append(q)
        return tuple(out)

    def panel_aspect_ratio(self) -> float:
        """Largest ratio of a panel's chordwise length to its spanwise width (flat grid edges)."""
        worst = 0.0
        for grid in self.grid_m:
            length = np.linalg.norm(np.diff(grid, axis=0), axis=2)          # (nc, ns+1)
            width = np.linalg.norm(np.diff(grid, axis=1), axis=2)           # (nc+1, ns)
            ratio = 0.5 * (length[:, 1:] + length[:, :-1]) / (0.5 * (width[1:] + width[:-1]))
            worst = max(worst, float(ratio.max()))
        return worst

    @property
    def reference_length_m(self) -> float:
        """Overall size of the lattice (m), the scale of tolerances."""
        pts = np.concatenate([g.reshape(-1, 3) for g in self.grid_m])
        return float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))


def surface_grid(surface: Surface, xi, eta, interpolation: str = "linear"):
    """Cambered and flat panel-corner grids (m) of one surface at chord fractions ``xi`` and span
    fractions ``eta``, with the leading edge (m), chord vector (m), camber and camber normal of
    each span station.

    The camber line is the parabola ``4 f xi (1 - xi) c`` offset to leeward.
    """
    le, chord_vec, camber, n_c = stations(surface, eta, interpolation)
    flat = le[None] + xi[:, None, None] * chord_vec[None]            # (nc+1, ns+1, 3)
    norm_c = np.linalg.norm(chord_vec, axis=1)
    lift = (4.0 * xi[:, None] * (1.0 - xi[:, None]) * (camber * norm_c)[None])
    return flat + lift[..., None] * n_c[None], flat, le, chord_vec, camber, n_c


def ring_collocation(q_m, xi) -> np.ndarray:
    """Three-quarter-chord points (nc, ns+1, 3) of every panel, placed on its ring's straight sides.

    The chord fraction is the panel's three-quarter point ``xi_i + 0.75 dxi_i``, but the
    point lies on the straight line between the ring's corners (quarter chords of panels
    ``i`` and ``i + 1``, the trailing edge for the last row), not on the cambered surface.
    On a cambered sail the surface sags from those lines by about ``f dx^2 / c``; a point
    that far off the plane of two chordwise filaments only a narrow strip apart sees their
    velocity almost in-plane, so a spanwise saw-tooth of circulation costs no normal
    velocity and the system turns near-singular: at 5 x 200 panels the demo main's foot
    strips carried circulations of +-275 m^2/s and cl 1249 (issue 18; the boundary
    condition belongs on the vortex sheet the rings stand for). On a flat panel this is the
    same point as before.
    """
    dxi = np.diff(xi)
    quarter = np.append(xi[:-1] + 0.25 * dxi, 1.0)                  # chord fraction of q rows
    t = (xi[:-1] + 0.75 * dxi - quarter[:-1]) / np.diff(quarter)     # along each ring side
    return q_m[:-1] + t[:, None, None] * (q_m[1:] - q_m[:-1])


def collocation_normals(flat, xi, chord_vec, camber, n_c, span_fraction) -> np.ndarray:
    """Unit normals (nc, ns, 3) of the cambered surface at the collocation points.

    The flat panel normal is tilted by the camber-line slope ``4 f (1 - 2 xi)``
    at the collocation point's chord fraction. The mean normal of a cambered
    panel (from its diagonals) has the slope at the panel's middle instead of
    its three-quarter point: the lift due to camber then converges only at
    first order and is ~10 % low with 10 chordwise panels.
    """
    d1 = flat[1:, 1:] - flat[:-1, :-1]
    d2 = flat[1:, :-1] - flat[:-1, 1:]
    n_flat = np.cross(d2, d1)
    n_flat /= np.linalg.norm(n_flat, axis=2, keepdims=True)
    f = span_fraction[:, None]
    u = chord_vec[:-1] + f * (chord_vec[1:] - chord_vec[:-1])
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    side = n_c[:-1] + f * (n_c[1:] - n_c[:-1])
    cam = camber[:-1] + span_fraction * (camber[1:] - camber[:-1])
    xi_cp = xi[:-1] + 0.75 * np.diff(xi)
    slope = 4.0 * cam[None, :] * (1.0 - 2.0 * xi_cp[:, None])                 # (nc, ns)
    sign = np.sign(np.einsum("ijk,jk->ij", n_flat, side))
    nrm = n_flat - (sign * slope)[..., None] * u[None]
    return nrm / np.linalg.norm(nrm, axis=2, keepdims=True)


def check_intersections(sections: Sections, interpolation: str = "linear", n_chord: int = 6,
                        per_section: int = 4) -> None:
    """Refuse surfaces that cut through each other.

    Every grid line of a coarse lattice of one surface (``n_chord`` panels,
    ``per_section`` strips per section interval) is tested against the
    triangles of every other surface (Moller-Trumbore, vectorized).

    Raises
    ------
    DataError
        Naming both surfaces and the first section line of each.
    """
    from .influence import ray_triangle

    surfs = sections.surfaces
    if len(surfs) < 2:
        return
    xi = cosine_spacing(n_chord)
    grids = [surface_grid(s, xi, cosine_spacing(per_section * (len(s.chord_m) - 1)),
                          interpolation)[0] for s in surfs]
    for a in range(len(surfs)):
        g = grids[a]
        start = np.concatenate([g[:-1].reshape(-1, 3), g[:, :-1].reshape(-1, 3)])
        step = np.concatenate([np.diff(g, axis=0).reshape(-1, 3), np.diff(g, axis=1).reshape(-1, 3)])
        for b in range(len(surfs)):
            if b == a:
                continue
            h = grids[b]
            p00, p10, p11, p01 = h[:-1, :-1], h[1:, :-1], h[1:, 1:], h[:-1, 1:]
            tri_a = np.concatenate([p00.reshape(-1, 3), p00.reshape(-1, 3)])
            tri_b = np.concatenate([p10.reshape(-1, 3), p11.reshape(-1, 3)])
            tri_c = np.concatenate([p11.reshape(-1, 3), p01.reshape(-1, 3)])
            # Grid lines ending on the other surface's edge (two halves of a split wing meet
            # there) touch it; only a crossing strictly inside a line is an intersection.
            t, hit = ray_triangle(start, step, tri_a, tri_b, tri_c, t_max=1.0 - 1e-6, t_min=1e-6)
            if hit.any():
                r, k = np.argwhere(hit)[0]
                z = float(start[r, 2] + t[r, k] * step[r, 2])
                sa, sb = surfs[a], surfs[b]
                raise DataError(sections.path, f"surfaces '{sa.name}' (from line {sa.line(0)}) and "
                                f"'{sb.name}' (from line {sb.line(0)}) intersect near z = {z:.4g} m; "
                                "thin lifting surfaces must not cut through each other",
                                line=sa.line(0))


def build_ring_lattice(sections: Sections, n_chord: int = 10, n_span: int = 40,
                       interpolation: str = "linear") -> Lattice:
    """Mesh every surface of ``sections`` into a lattice of vortex rings (``kind="ring"``).

    Callers build lattices of every kind, checked, through
    :func:`coefpack.panel.geometry.build_lattice`, whose parameters these are.
    """
    xi = cosine_spacing(n_chord)
    eta = cosine_spacing(n_span)
    grids, coll, normals, areas = [], [], [], []
    seg_a, seg_b, rows, cols, vals, spanwise, strip1, strip2 = [], [], [], [], [], [], [], []
    te_nodes, leg_rows, leg_cols, leg_vals = [], [], [], []
    te_strip_nodes, te_panel, strip_surface = [], [], []
    strip_mid, strip_width, strip_chord = [], [], []
    incidence = {}
    n_seg = n_leg = 0
    per = n_chord * n_span
    for si, surf in enumerate(sections.surfaces):
        grid, flat, le, chord_vec, camber, n_c = surface_grid(surf, xi, eta, interpolation)
        norm_c = np.linalg.norm(chord_vec, axis=1)
        grids.append(grid)
        incidence[surf.name] = {"eta": eta, "le_m": le, "chord_vec_m": chord_vec}
        qc = le + 0.25 * chord_vec
        strip_mid.append(0.5 * (qc[1:] + qc[:-1]))
        strip_width.append(np.linalg.norm(np.diff(qc, axis=0), axis=1))
        strip_chord.append(0.5 * (norm_c[1:] + norm_c[:-1]))
        off = si * per
        # Ring corners: quarter chord of each panel; the last ring ends on the trailing edge.
        q = grid.copy()
        q[:-1] = grid[:-1] + 0.25 * (grid[1:] - grid[:-1])
        # Collocation: three-quarter chord; spanwise at the cosine mid-angle of the strip, not
        # its arithmetic middle. With the legs at cosine nodes this is the Multhopp/Lan
        # placement: the elliptic loading is then reproduced almost exactly and the span
        # efficiency converges like 1/n^2 instead of 1/n (the arithmetic middle puts the tip
        # control point too far inboard of a tip strip that carries almost no load).
        p34 = ring_collocation(q, xi)
        f = span_collocation_fraction(n_span)[None, :, None]
        coll.append((p34[:, :-1] + f * (p34[:, 1:] - p34[:, :-1])).reshape(-1, 3))
        normals.append(collocation_normals(flat, xi, chord_vec, camber, n_c,
                                           span_collocation_fraction(n_span)).reshape(-1, 3))
        fd1 = flat[1:, 1:] - flat[:-1, :-1]
        fd2 = flat[1:, :-1] - flat[:-1, 1:]
        areas.append((0.5 * np.linalg.norm(np.cross(fd2, fd1), axis=2)).reshape(-1))
        pid = off + np.arange(per).reshape(n_chord, n_span)
        strip_ids = si * n_span + np.arange(n_span)
        # Spanwise filaments q[i, j] -> q[i, j+1], i < nc: +1 from ring (i, j), -1 from (i-1, j).
        a = q[:-1, :-1].reshape(-1, 3)
        b = q[:-1, 1:].reshape(-1, 3)
        ids = n_seg + np.arange(per).reshape(n_chord, n_span)
        rows += [ids.ravel(), ids[1:].ravel()]
        cols += [pid.ravel(), pid[:-1].ravel()]
        vals += [np.ones(per), -np.ones(per - n_span)]
        seg_a.append(a), seg_b.append(b)
        spanwise.append(np.ones(per, bool))
        js = np.broadcast_to(strip_ids, (n_chord, n_span)).ravel()
        strip1.append(js), strip2.append(js)
        n_seg += per
        # Chordwise filaments q[i, k] -> q[i+1, k]: +1 from ring (i, k-1), -1 from ring (i, k).
        a = q[:-1].reshape(-1, 3)
        b = q[1:].reshape(-1, 3)
        ids = n_seg + np.arange(n_chord * (n_span + 1)).reshape(n_chord, n_span + 1)
        rows += [ids[:, 1:].ravel(), ids[:, :-1].ravel()]
        cols += [pid.ravel(), pid.ravel()]
        vals += [np.ones(per), -np.ones(per)]
        seg_a.append(a), seg_b.append(b)
        spanwise.append(np.zeros(n_chord * (n_span + 1), bool))
        k = np.arange(n_span + 1)
        left = si * n_span + np.clip(k - 1, 0, n_span - 1)
        right = si * n_span + np.clip(k, 0, n_span - 1)
        strip1.append(np.broadcast_to(left, (n_chord, n_span + 1)).ravel())
        strip2.append(np.broadcast_to(right, (n_chord, n_span + 1)).ravel())
        n_seg += n_chord * (n_span + 1)
        # Semi-infinite legs from the trailing-edge nodes: leg k = gamma(te, k-1) - gamma(te, k).
        te_nodes.append(q[-1])
        te_row = pid[-1]
        leg_ids = n_leg + np.arange(n_span + 1)
        leg_rows += [leg_ids[1:], leg_ids[:-1]]
        leg_cols += [te_row, te_row]
        leg_vals += [np.ones(n_span), -np.ones(n_span)]
        te_strip_nodes.append(np.column_stack([leg_ids[:-1], leg_ids[1:]]))
        te_panel.append(te_row)
        strip_surface.append(np.full(n_span, si))
        n_leg += n_span + 1
    n = per * len(sections.surfaces)
    seg_inc = Incidence(np.concatenate(vals), np.concatenate(rows), np.concatenate(cols), (n_seg, n))
    leg_inc = Incidence(np.concatenate(leg_vals), np.concatenate(leg_rows), np.concatenate(leg_cols),
                        (n_leg, n))
    return Lattice(
        names=tuple(s.name for s in sections.surfaces), n_chord=n_chord, n_span=n_span,
        grid_m=tuple(grids), collocation_m=np.concatenate(coll), normal=np.concatenate(normals),
        panel_area_m2=np.concatenate(areas), seg_a_m=np.concatenate(seg_a),
        seg_b_m=np.concatenate(seg_b), seg_incidence=seg_inc, seg_spanwise=np.concatenate(spanwise),
        seg_strip=np.concatenate(strip1), seg_strip2=np.concatenate(strip2),
        te_m=np.concatenate(te_nodes), leg_incidence=leg_inc,
        te_strip_nodes=np.concatenate(te_strip_nodes), te_panel=np.concatenate(te_panel),
        strip_surface=np.concatenate(strip_surface), strip_mid_m=np.concatenate(strip_mid),
        strip_width_m=np.concatenate(strip_width), strip_chord_m=np.concatenate(strip_chord),
        station_incidence=incidence, path=sections.path,
        section_lines=tuple(s.lines for s in sections.surfaces),
        legs_m=np.concatenate(te_nodes), legs_incidence=leg_inc,
    )
