"""Sail-plan meshes: slice a mesh into sections, export a lattice and its wake as a mesh.

A mesh (``.stl``, ``.obj``, ``.ply``) may stand in for ``geometry/sailplan.csv``
(docs/raw-data.md): it is cut into horizontal sections with trimesh. Each
connected body of the mesh is one surface; bodies are named by decreasing
area ``main``, ``jib``, then ``surface3`` ... (a mesh carries no names). A
slice of a thin (open) sail surface is a polyline; its two ends are the
leading edge (the forward one, larger x: chords point aft) and the trailing
edge. A slice of a closed (double-skin) body is a loop, whose leading and
trailing edges are taken as the two points farthest apart. The camber is the
largest offset of the slice from its chord, positive to leeward (``chord x
z``), divided by the chord.

By default the cutting planes are the body's own vertex heights (a mesh built
from sections is then read back exactly), the lowest and highest moved inwards
by ``1e-6`` of the height so that a plane never runs along the foot or head edge.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coefpack.errors import DataError

from .geometry import Lattice, Sections, make_surface

SURFACE_NAMES = ("main", "jib")
MAX_LEVELS = 40
INSET = 1e-6


def _bodies(mesh):
    """Connected bodies of ``mesh`` (list of Trimesh), largest area first."""
    import trimesh

    labels = trimesh.graph.connected_component_labels(mesh.face_adjacency, node_count=len(mesh.faces))
    bodies = [mesh.submesh([np.flatnonzero(labels == k)], append=True, repair=False)
              for k in np.unique(labels)]
    return sorted(bodies, key=lambda b: (-round(float(b.area), 9), tuple(b.bounds[0])))


def _levels(body, n_sections):
    z = body.vertices[:, 2]
    lo, hi = float(z.min()), float(z.max())
    if hi - lo <= 0.0:
        return np.array([])
    if n_sections is None:
        levels = np.unique(np.round(z, 9))
        if len(levels) > MAX_LEVELS:
            levels = levels[np.round(np.linspace(0, len(levels) - 1, MAX_LEVELS)).astype(int)]
    else:
        levels = np.linspace(lo, hi, int(n_sections))
    levels = np.clip(levels, lo + INSET * (hi - lo), hi - INSET * (hi - lo))
    return np.unique(levels)


def _section(segments):
    """Leading edge, trailing edge (m) and camber of one slice, from its line segments (k, 2, 3)."""
    pts = segments.reshape(-1, 3)
    key = np.round(pts, 9)
    uniq, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    ends = uniq[counts == 1]
    if len(ends) >= 2:
        cand = ends
    else:
        cand = uniq
    d2 = np.sum((cand[:, None] - cand[None]) ** 2, axis=2)
    i, j = np.unravel_index(np.argmax(d2), d2.shape)
    a, b = cand[i], cand[j]
    le, te = (a, b) if a[0] >= b[0] else (b, a)
    chord = te - le
    c = np.linalg.norm(chord)
    if c == 0.0:
        return le, te, 0.0
    normal = np.cross(chord / c, [0.0, 0.0, 1.0])
    normal /= max(np.linalg.norm(normal), 1e-300)
    off = (uniq - le) @ normal
    k = int(np.argmax(np.abs(off)))
    return le, te, float(off[k] / c)


def sections_from_mesh(path, n_sections: int | None = None) -> Sections:
    """Slice a sail-plan mesh into horizontal sections, one surface per connected body.

    Parameters
    ----------
    path : str or Path
        ``.stl``, ``.obj`` or ``.ply`` file, full scale, boat axes (m).
    n_sections : int, optional
        Sections per surface, evenly spaced from foot to head; default: the
        body's own vertex heights (at most 40).

    Raises
    ------
    DataError
        The file cannot be read, holds no triangles, or a body slices into
        fewer than two sections (e.g. a flat horizontal mesh).
    """
    import trimesh

    path = str(path)
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise DataError(path, f"cannot read the mesh: {exc}") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise DataError(path, "the mesh holds no triangles: it slices into no sections")
    surfaces = []
    for k, body in enumerate(_bodies(mesh)):
        name = SURFACE_NAMES[k] if k < len(SURFACE_NAMES) else f"surface{k + 1}"
        rows = []
        for z in _levels(body, n_sections):
            seg = trimesh.intersections.mesh_plane(body, plane_normal=[0.0, 0.0, 1.0],
                                                   plane_origin=[0.0, 0.0, z])
            if len(seg):
                rows.append(_section(np.asarray(seg, dtype=float)))
        if len(rows) < 2:
            raise DataError(path, f"body {k + 1} of the mesh ('{name}', z {body.bounds[0, 2]:.4g} .. "
                            f"{body.bounds[1, 2]:.4g} m) slices into {len(rows)} horizontal "
                            "section(s); a lifting surface needs at least two")
        le = np.array([r[0] for r in rows])
        te = np.array([r[1] for r in rows])
        surfaces.append(make_surface(name, le, te, np.array([r[2] for r in rows]), path))
    return Sections(path=path, surfaces=tuple(surfaces))


def read_sections(path, n_sections: int | None = None) -> Sections:
    """Sections from ``sailplan.csv`` or from a mesh, by the file's extension."""
    from .geometry import read_sections_csv

    suffix = Path(path).suffix.lower()
    if suffix in (".stl", ".obj", ".ply"):
        return sections_from_mesh(path, n_sections)
    return read_sections_csv(path)


# --------------------------------------------------------------------------- #
# Export
# --------------------------------------------------------------------------- #
def lattice_mesh(lattice: Lattice, leg_dir=None, wake_length_m: float | None = None):
    """The lattice's panels and its wake ribbons as one ``trimesh.Trimesh``.

    Parameters
    ----------
    lattice : Lattice
        Panels (cambered corner grid) to export, two triangles per panel.
    leg_dir : (t, 3) array, optional
        Unit direction of the trailing leg at each trailing-edge node (e.g.
        ``Solver.leg_dir``); without it no wake is exported.
    wake_length_m : float, optional
        Length of the drawn wake (the solver's is infinite); default twice the
        lattice size.

    The face attribute ``face_attributes["part"]`` is 0 on panels, 1 on the
    wake, so a viewer can colour them apart.
    """
    import trimesh

    verts, faces, part = [], [], []
    base = 0

    def quads(grid, tag):
        nonlocal base
        n0, n1 = grid.shape[:2]
        idx = base + np.arange(n0 * n1).reshape(n0, n1)
        a, b, c, d = idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]
        f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
        verts.append(grid.reshape(-1, 3))
        faces.append(f)
        part.append(np.full(len(f), tag))
        base += n0 * n1

    for grid in lattice.grid_m:
        quads(grid, 0)
    if leg_dir is not None:
        length = 2.0 * lattice.reference_length_m if wake_length_m is None else float(wake_length_m)
        per = lattice.n_span + 1
        for si, grid in enumerate(lattice.grid_m):
            te = grid[-1]
            d = leg_dir[si * per:(si + 1) * per]
            quads(np.stack([te, te + length * d]), 1)
    mesh = trimesh.Trimesh(vertices=np.concatenate(verts), faces=np.concatenate(faces), process=False)
    mesh.face_attributes["part"] = np.concatenate(part)
    return mesh


def export_mesh(lattice: Lattice, path, leg_dir=None, wake_length_m: float | None = None) -> Path:
    """Write :func:`lattice_mesh` to ``path``; the format follows the extension (stl, ply, obj, glb)."""
    path = Path(path)
    mesh = lattice_mesh(lattice, leg_dir, wake_length_m)
    try:
        mesh.export(str(path))
    except (ValueError, KeyError) as exc:
        raise DataError(str(path), f"cannot export the mesh: {exc}") from None
    return path
