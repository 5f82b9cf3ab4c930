"""Three-dimensional report figures written as SVG directly: a surface, wireframes and points in a box.

The two 3-D figures of the QA report (the hull's resistance surface, seed 000
Fig. 15, and the vortex lattice at both ends of the twist range) need
``plot_surface``, ``plot_wireframe`` and ``scatter`` inside a box seen from
``view_init(elev, azim)``. This module draws them with matplotlib's view
convention (the eye along ``(cos e cos a, cos e sin a, sin e)``, an
orthographic projection, ``set_box_aspect`` default ``(4, 4, 3)``): the three
back panes with their grid, ticks on the near edges, surface facets sorted far
to near (painter's order). matplotlib, which it replaces, cost the report its
import and two draws per figure. Text and layout rules are those of
:mod:`.svgplot`.
"""

from __future__ import annotations

import math

import numpy as np

from . import svgplot
from .svgplot import TICK_PT, LABEL_PT, fmt_pt, text_svg, wrap, svg_color

# matplotlib's viridis at nine equally spaced points (linear in between)
VIRIDIS = np.array([(68, 1, 84), (71, 44, 122), (59, 81, 139), (44, 113, 142), (33, 144, 141),
                    (39, 173, 129), (92, 200, 99), (170, 220, 50), (253, 231, 37)], float)
LABEL_ROOM_PT = 46.0   # room around the projected box for tick and axis labels


def viridis(v: np.ndarray) -> list:
    """``#rrggbb`` of values in ``[0, 1]``."""
    pos = np.clip(np.asarray(v, float), 0.0, 1.0) * (len(VIRIDIS) - 1)
    i = np.minimum(pos.astype(int), len(VIRIDIS) - 2)
    rgb = VIRIDIS[i] + (VIRIDIS[i + 1] - VIRIDIS[i]) * (pos - i)[:, None]
    return ["#%02x%02x%02x" % tuple(int(round(c)) for c in row) for row in rgb]


class Axes3D:
    """One 3-D panel: what was drawn on it, turned into SVG by :class:`Figure3D`."""

    def __init__(self):
        self.items, self.points = [], []
        self.labels = ["", "", ""]
        self.title = ""
        self.elev, self.azim = 30.0, -60.0
        self.aspect = np.array([4.0, 4.0, 3.0])
        self.max_ticks = [6, 6, 6]
        self.legend_args = None
        self.visible = True

    def plot_surface(self, x, y, z, alpha=1.0, **_):
        grid = np.stack([np.asarray(v, float) for v in (x, y, z)], axis=-1)
        self.items.append({"kind": "surface", "grid": grid, "alpha": alpha})
        self.points.append(grid.reshape(-1, 3))

    def plot_wireframe(self, x, y, z, color=None, lw=1.0, label=None, **_):
        grid = np.stack([np.asarray(v, float) for v in (x, y, z)], axis=-1)
        self.items.append({"kind": "line", "grid": grid, "color": svg_color(color, len(self.items)), "lw": lw,
                           "label": label})
        self.points.append(grid.reshape(-1, 3))

    def scatter(self, x, y, z, color=None, s=20, label=None, **_):
        p = np.column_stack([np.asarray(v, float).ravel() for v in (x, y, z)])
        self.items.append({"kind": "scatter", "p": p, "fill": svg_color(color), "edge": svg_color(color),
                           "size": math.sqrt(s), "alpha": 1.0, "marker": "o", "lw": 1.0, "label": label})
        self.points.append(p)

    def set_xlabel(self, text):
        self.labels[0] = str(text)

    def set_ylabel(self, text):
        self.labels[1] = str(text)

    def set_zlabel(self, text):
        self.labels[2] = str(text)

    def set_title(self, text, fontsize=9, **_):
        self.title = str(text)

    def view_init(self, elev=30.0, azim=-60.0):
        self.elev, self.azim = float(elev), float(azim)

    def set_box_aspect(self, aspect):
        self.aspect = np.asarray(aspect, float)

    def set_max_ticks(self, axis: int, n: int):
        """At most about ``n`` ticks on axis ``axis`` (0, 1, 2 for x, y, z)."""
        self.max_ticks[axis] = int(n)

    def legend(self, fontsize=svgplot.LEGEND_PT, title=None, markerscale=1.0, **_):
        self.legend_args = {"size": float(fontsize), "title": title, "markerscale": markerscale}

    def set_visible(self, visible):
        self.visible = bool(visible)


class Figure3D(svgplot.Figure):
    """A grid of :class:`Axes3D`; written like :class:`.svgplot.Figure`."""

    def __init__(self, nrows: int, ncols: int, panel_in):
        super().__init__(nrows, ncols, panel_in)
        self.axes = [Axes3D() for _ in range(nrows * ncols)]

    @staticmethod
    def panel_svg(ax, x0: float, y0: float, w: float, h: float) -> str:
        return _panel_svg(ax, x0, y0, w, h)


def panels(n: int, ncols: int = 3, panel_in=(3.6, 2.7)):
    """A figure of ``n`` 3-D panels in rows of ``ncols``; returns ``(fig, axes)``."""
    ncols = max(1, min(ncols, n))
    fig = Figure3D(-(-n // ncols), ncols, panel_in)
    for ax in fig.axes[n:]:
        ax.set_visible(False)
    return fig, fig.axes[:n]


def _view(ax: Axes3D):
    """Screen right, screen up and the direction to the eye, in box coordinates."""
    e, a = math.radians(ax.elev), math.radians(ax.azim)
    right = np.array([-math.sin(a), math.cos(a), 0.0])
    up = np.array([-math.sin(e) * math.cos(a), -math.sin(e) * math.sin(a), math.cos(e)])
    eye = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    return right, up, eye


def _panel_svg(ax: Axes3D, x0: float, y0: float, w: float, h: float) -> str:
    pts = np.concatenate(ax.points) if ax.points else np.zeros((1, 3))
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    hi = np.where(hi - lo > 0, hi, lo + 1.0)
    scale_box = ax.aspect / np.max(ax.aspect)
    right, up, eye = _view(ax)

    def box(p):  # data to box coordinates centred on the box
        return ((np.asarray(p, float) - lo) / (hi - lo) - 0.5) * scale_box

    corners = box(np.array([[lo[0] + (hi[0] - lo[0]) * i, lo[1] + (hi[1] - lo[1]) * j, lo[2] + (hi[2] - lo[2]) * k]
                            for i in (0, 1) for j in (0, 1) for k in (0, 1)]))
    sx, sy = corners @ right, corners @ up
    title_lines = wrap(ax.title, w - 8, 9.0) if ax.title else []
    top = 6 + 11.25 * len(title_lines)
    room_w, room_h = w - 2 * LABEL_ROOM_PT, h - top - 2 * LABEL_ROOM_PT + 12
    s = min(room_w / max(np.ptp(sx), 1e-9), room_h / max(np.ptp(sy), 1e-9))
    cx, cy = x0 + w / 2, y0 + top + (h - top) / 2

    def screen(p):
        b = box(p)
        return cx + s * (b @ right - 0.5 * (sx.max() + sx.min())), cy - s * (b @ up - 0.5 * (sy.max() + sy.min()))

    out = ["<g>"] + _box_svg(ax, lo, hi, eye, screen, (cx, cy))
    for item in sorted(ax.items, key=lambda i: {"surface": 0, "line": 1, "scatter": 2}[i["kind"]]):
        out.append(DRAW3D[item["kind"]](item, screen, box, eye))
    for k, line in enumerate(title_lines):
        out.append(text_svg(x0 + w / 2, y0 + 4 + 9.0 * (1 + 1.25 * k) - 1, line, 9.0))
    if ax.legend_args is not None:
        legend = svgplot.Axes()
        legend.items = [i for i in ax.items if i.get("label")]
        legend.legend_args = ax.legend_args
        out.append(svgplot.legend_svg(legend, (x0 + 4, y0 + top, w - 8, h - top)))
    out.append("</g>")
    return "\n".join(o for o in out if o)


def _box_svg(ax, lo, hi, eye, screen, centre) -> list:
    """The three back panes with grid lines at the ticks, then ticks and labels on near edges."""
    ticks = [svgplot.nice_ticks(lo[i], hi[i], ax.max_ticks[i]) for i in range(3)]
    back = np.where(eye > 0, lo, hi)      # the pane of each axis that faces away from the eye
    front = np.where(eye > 0, hi, lo)
    out = []
    for i in range(3):
        j, k = [a for a in range(3) if a != i]
        quad = []
        for a, b in ((lo[j], lo[k]), (hi[j], lo[k]), (hi[j], hi[k]), (lo[j], hi[k])):
            p = np.empty(3)
            p[i], p[j], p[k] = back[i], a, b
            quad.append(screen(p))
        out.append('<path d="M' + "L".join(f"{fmt_pt(x)} {fmt_pt(y)}" for x, y in quad) +
                   'Z" fill="#f2f2f2" stroke="#bbbbbb" stroke-width="0.6"/>')
        grid = []
        for axis, other in ((j, k), (k, j)):
            for t in ticks[axis]:
                a, b = np.empty(3), np.empty(3)
                a[i] = b[i] = back[i]
                a[axis] = b[axis] = t
                a[other], b[other] = lo[other], hi[other]
                (xa, ya), (xb, yb) = screen(a), screen(b)
                grid.append(f"M{fmt_pt(xa)} {fmt_pt(ya)}L{fmt_pt(xb)} {fmt_pt(yb)}")
        out.append(f'<path d="{"".join(grid)}" stroke="#d0d0d0" stroke-width="0.5" fill="none"/>')
    for i in range(3):
        out += _axis_svg(ax, i, ticks[i], lo, hi, back, front, screen, centre)
    return out


def _axis_svg(ax, i, ticks, lo, hi, back, front, screen, centre) -> list:
    """Ticks and labels of axis ``i`` on an edge of the floor (x, y) or the side (z), pointing outward."""
    j, k = [a for a in range(3) if a != i]
    edge = np.empty(3)
    if i < 2:  # on the floor, on the side of the other horizontal axis nearer the eye
        edge[2], edge[j if j != 2 else k] = back[2], front[j if j != 2 else k]
    else:      # the vertical edge furthest right on the screen
        best = max(((a, b) for a in (lo[0], hi[0]) for b in (lo[1], hi[1])),
                   key=lambda ab: screen(np.array([ab[0], ab[1], lo[2]]))[0])
        edge[0], edge[1] = best
    out = []
    mid = edge.copy()
    mid[i] = 0.5 * (lo[i] + hi[i])
    mx, my = screen(mid)
    dx, dy = mx - centre[0], my - centre[1]
    norm = math.hypot(dx, dy) or 1.0
    dx, dy = dx / norm, dy / norm
    labels = svgplot.tick_labels(ticks)
    for t, text in zip(ticks, labels):
        p = edge.copy()
        p[i] = t
        x, y = screen(p)
        out.append(f'<path d="M{fmt_pt(x)} {fmt_pt(y)}l{fmt_pt(4 * dx)} {fmt_pt(4 * dy)}" stroke="#444444" stroke-width="0.6"/>')
        anchor = "start" if dx > 0.3 else "end" if dx < -0.3 else "middle"
        out.append(text_svg(x + 7 * dx, y + 9 * dy + 0.35 * TICK_PT, text, TICK_PT, anchor=anchor))
    if ax.labels[i]:
        width = max((svgplot.text_width(s, TICK_PT) for s in labels), default=0.0)
        reach = 12 + (width if abs(dx) > 0.3 else TICK_PT) + 4
        if i == 2:  # vertical, as matplotlib sets it, beside the tick labels
            out.append(text_svg(mx + (reach + 0.5 * LABEL_PT) * math.copysign(1.0, dx), my, ax.labels[i], LABEL_PT,
                             rotate=True))
        else:
            out.append(text_svg(mx + reach * dx, my + reach * dy + 0.35 * LABEL_PT, ax.labels[i], LABEL_PT))
    return out


def _surface_svg(item, screen, box, eye) -> str:
    g = item["grid"]
    z = g[..., 2]
    finite = np.isfinite(z)
    zlo, zhi = float(np.nanmin(z)), float(np.nanmax(z))
    facets = []
    for r in range(g.shape[0] - 1):
        for c in range(g.shape[1] - 1):
            if finite[r:r + 2, c:c + 2].all():
                corners = np.array([g[r, c], g[r, c + 1], g[r + 1, c + 1], g[r + 1, c]])
                facets.append((float(box(corners.mean(axis=0)) @ eye), corners))
    facets.sort(key=lambda f: f[0])                      # far first
    if not facets:
        return ""
    shade = viridis([(f[1][:, 2].mean() - zlo) / max(zhi - zlo, 1e-300) for f in facets])
    out = []
    for (_, corners), colour in zip(facets, shade):
        xy = [screen(p) for p in corners]
        out.append('<path d="M' + "L".join(f"{fmt_pt(x)} {fmt_pt(y)}" for x, y in xy) +
                   f'Z" fill="{colour}" fill-opacity="{item["alpha"]:g}" stroke="{colour}" '
                   f'stroke-opacity="{item["alpha"]:g}" stroke-width="0.3"/>')
    return "".join(out)


def _wireframe_svg(item, screen, box, eye) -> str:
    g = item["grid"]
    path = []
    for line in list(g) + list(g.transpose(1, 0, 2)):
        ok = np.all(np.isfinite(line), axis=1)
        for a, b in svgplot.runs(ok):
            path.append("M" + "L".join("%s %s" % tuple(fmt_pt(v) for v in screen(p)) for p in line[a:b]))
    return (f'<path d="{"".join(path)}" stroke="{item["color"]}" stroke-width="{item["lw"]:g}" fill="none"/>'
            if path else "")


def _scatter3d_svg(item, screen, box, eye) -> str:
    xy = np.array([screen(p) for p in item["p"] if np.all(np.isfinite(p))]).reshape(-1, 2)
    flat = dict(item, x=xy[:, 0], y=xy[:, 1])
    return svgplot.scatter_svg(flat, lambda v: v, lambda v: v, None)


DRAW3D = {"surface": _surface_svg, "line": _wireframe_svg, "scatter": _scatter3d_svg}
