"""A cell tree over the unit box that answers most convex-hull tests without touching a facet (numpy only).

A validity range cut to the data's convex hull (docs/pack-format.md,
"Validity") calls a point outside when any facet has ``a · s + b > 1e-7``.
A 5-D hull of a few thousand scattered points has ~10^4 facets, so testing
every point against every facet costs ``2 d F`` flops a point (9e4 for
9,170 facets): more than the surface it guards.

The test here gives the same answer with far less work. The unit box of the
scaled inputs is cut into a grid of cells, and each cell is classified
against every facet by the facet's exact range over the cell (a linear
function's extremes over a box are ``a · centre + b ± sum_i |a_i| h_i``):

* **inside**: every facet's maximum over the cell is at most the tolerance
  (less a margin), so every point of the cell passes every facet;
* **outside**: some facet's minimum over the cell exceeds the tolerance (plus
  the margin), so every point of the cell fails it;
* **mixed**: the facets neither certainly passed nor certainly failed (the
  *active* ones) are kept; a mixed cell with many of them is split in two
  along every axis and its children are classified against those alone
  (an octree in ``d`` dimensions, H. Samet, "The Design and Analysis of
  Spatial Data Structures", Addison-Wesley 1990, ch. 1).

A point then costs a few integer operations to find its cell and, only in a
mixed leaf, the exact test against the leaf's active facets -- the same
expression ``s @ a.T + b > tolerance`` the plain test evaluates, on a subset
of the facets. The margin (1e-9 in ``s``) is six orders of magnitude above
the rounding of a 5-term dot product of numbers of order one, and every cell
is widened by 1e-8 so that points the box test admits just outside ``[0, 1]``,
or put into a neighbouring cell by rounding, are still covered: a point the
tree certifies is one the plain test answers the same way, so the answer is
exactly the plain test's for every point.
"""

from __future__ import annotations

import numpy as np

#: Classification margin in scaled coordinates (far above dot-product rounding, far below any cell).
MARGIN = 1e-9
#: Every cell is widened by this on each side (covers the box tolerance and index rounding).
PAD = 1e-8
# The tree's shape, tuned on the 5-D hulls of 2,250 and 20,000 scattered points (9,170 and 23,942
# facets; docs/sweeps.md): a finer root grid or more splits cost more to build than they save per
# query (a point in a mixed leaf costs 10 flops per active facet; a leaf visited, a few numpy calls).
#: Cells of the root grid, at most (``G**d <= ROOT_CELLS``).
ROOT_CELLS = 4096
#: A mixed cell with at most this many active facets is a leaf.
LEAF_FACETS = 200
#: Deepest split below the root grid, and a bound on the tree's nodes.
MAX_DEPTH = 2
MAX_NODES = 10_000
# Cells classified per block at the root (bounds the (cells, facets) work array).
_BLOCK_FLOATS = 1 << 21

INSIDE, OUTSIDE, MIXED, SPLIT = 0, 1, 2, 3


def _classify(centres, half_width, normals, offsets, tolerance, pad):
    """Status of cells ``centre ± half_width`` and the boolean (cells, facets) mask of facets active in them.

    A facet's extremes over a box are ``a · centre + b ± sum_i |a_i| h_i``; both tests compare
    ``a · centre`` with a per-facet threshold, so the (cells, facets) work is one product and two
    comparisons.
    """
    reach = np.abs(normals).sum(axis=1) * (half_width + pad)
    along = centres @ normals.T
    active = along > (tolerance - MARGIN) - offsets - reach        # maximum above the tolerance
    failed = (along > (tolerance + MARGIN) - offsets + reach).any(axis=1)  # minimum above it
    status = np.where(failed, OUTSIDE, np.where(active.any(axis=1), MIXED, INSIDE))
    return status, active


class HullCells:
    """The cell tree of one hull; :meth:`outside` is ``any(s @ a.T + b > tolerance)`` row by row.

    Parameters
    ----------
    normals : ndarray, shape ``(facets, d)``
        The facets' ``a`` in unit-box coordinates ``s``.
    offsets : ndarray, shape ``(facets,)``
        The facets' ``b``.
    tolerance : float
        The facet tolerance (1e-7 in every pack).
    box_tolerance : float
        How far outside ``[0, 1]`` the caller's box test lets a point pass (1e-9); the cells are
        widened by it and :data:`PAD`.
    """

    def __init__(self, *, normals: np.ndarray, offsets: np.ndarray, tolerance: float, box_tolerance: float):
        self.normals = np.ascontiguousarray(normals, dtype=float)
        self.offsets = np.ascontiguousarray(offsets, dtype=float)
        self.tolerance = float(tolerance)
        self.pad = PAD + float(box_tolerance)
        d = self.normals.shape[1]
        self.d = d
        self.root = max(2, int(np.floor(ROOT_CELLS ** (1.0 / d) + 1e-9)))
        # Child code c of a split cell: bit (d - 1 - i) of c is the upper half along axis i.
        self._bits = (np.arange(2 ** d)[:, None] >> np.arange(d - 1, -1, -1)[None, :]) & 1
        self._build()

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        """Classify the root grid against every facet, then split mixed cells level by level
        (breadth first, so a node budget refines the coarse cells evenly)."""
        g, d = self.root, self.d
        corners = np.stack(np.meshgrid(*([np.arange(g)] * d), indexing="ij"), axis=-1).reshape(-1, d)
        all_facets = np.arange(self.normals.shape[0], dtype=np.int32)
        step = max(1, _BLOCK_FLOATS // max(1, all_facets.size))
        # Per node: status, first child, and its facets as a CSR list (pieces concatenated at the end).
        status, first_child, counts, pieces = [], [], [], []
        to_split = []  # (node, integer corner, active facets) of the level being built
        for start in range(0, corners.shape[0], step):
            block = corners[start:start + step]
            to_split += self._append(status, first_child, counts, pieces, block, 1.0 / g, all_facets, level=0)
        n_nodes, level = corners.shape[0], 0
        while to_split:
            level += 1
            width = 1.0 / (g * 2 ** level)
            next_level = []
            for node, corner, active in to_split:
                if n_nodes + 2 ** d > MAX_NODES:
                    break  # the rest stay mixed leaves with their facets: still exact, only slower
                status[node], first_child[node] = SPLIT, n_nodes
                counts[node], pieces[node] = 0, all_facets[:0]
                n_nodes += 2 ** d
                next_level += self._append(status, first_child, counts, pieces, 2 * corner + self._bits,
                                           width, active, level=level)
            to_split = next_level
        self.status = np.asarray(status, dtype=np.int8)
        self.first_child = np.asarray(first_child, dtype=np.int64)
        self.facet_start = np.concatenate([[0], np.cumsum(counts, dtype=np.int64)])
        self.facet_index = np.concatenate(pieces).astype(np.int32) if pieces else all_facets[:0]

    def _append(self, status, first_child, counts, pieces, corners, width, facets, *, level) -> list:
        """Classify cells (integer ``corners`` at cell ``width``) against ``facets`` and append them
        as nodes; return those to split at the next level."""
        st, act = _classify((corners + 0.5) * width, width / 2, self.normals[facets], self.offsets[facets],
                            self.tolerance, self.pad)
        act &= (st == MIXED)[:, None]
        rows, cols = np.nonzero(act)
        n_act = np.bincount(rows, minlength=corners.shape[0])
        first = len(status)
        status.extend(st.tolist())
        first_child.extend([-1] * corners.shape[0])
        counts.extend(n_act.tolist())
        chosen = facets[cols]
        cuts = np.cumsum(n_act)[:-1]
        per_cell = np.split(chosen, cuts)
        pieces.extend(per_cell)
        if level >= MAX_DEPTH:
            return []
        split = np.flatnonzero(n_act > LEAF_FACETS)
        return [(first + int(j), corners[j], per_cell[j]) for j in split]

    @property
    def n_nodes(self) -> int:
        return int(self.status.size)

    # ------------------------------------------------------------------ query
    def leaves(self, s: np.ndarray) -> np.ndarray:
        """The leaf holding each scaled point (rows of ``s``, inside the box up to its tolerance)."""
        g, d = self.root, self.d
        cell = np.minimum(np.maximum(np.floor(s * g), 0), g - 1).astype(np.int64)
        node = np.ravel_multi_index(tuple(cell.T), (g,) * d)
        weights = 1 << np.arange(d - 1, -1, -1)
        rows = np.flatnonzero(self.status[node] == SPLIT)
        cells_per_axis = g
        while rows.size:
            cells_per_axis *= 2
            finer = np.minimum(np.maximum(np.floor(s[rows] * cells_per_axis), 0),
                               cells_per_axis - 1).astype(np.int64)
            # Rounding can put a point one cell beside its parent's half: the clip keeps it in the
            # parent, within PAD of the child's box.
            bit = np.minimum(np.maximum(finer - 2 * cell[rows], 0), 1)
            cell[rows] = 2 * cell[rows] + bit
            node[rows] = self.first_child[node[rows]] + bit @ weights
            rows = rows[self.status[node[rows]] == SPLIT]
        return node

    def outside(self, s: np.ndarray) -> np.ndarray:
        """True where a point fails some facet: ``np.any(s @ a.T + b > tolerance, axis=1)``."""
        node = self.leaves(s)
        st = self.status[node]
        out = st == OUTSIDE
        rows = np.flatnonzero(st == MIXED)
        if rows.size == 0:
            return out
        order = rows[np.argsort(node[rows], kind="stable")]
        leaf = node[order]
        cuts = np.flatnonzero(np.diff(leaf)) + 1
        for grp in np.split(order, cuts):
            k = node[grp[0]]
            f = self.facet_index[self.facet_start[k]:self.facet_start[k + 1]]
            out[grp] = np.any(s[grp] @ self.normals[f].T + self.offsets[f] > self.tolerance, axis=1)
        return out
