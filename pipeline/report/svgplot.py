"""Two-dimensional report figures written as SVG directly: scatter, lines, bands, bars, axes, legends.

The QA report's 2-D figures need a dozen drawing calls, and matplotlib spent
nine of the report's twelve CPU seconds on them (two full draws per figure for
its constrained layout, tick and text machinery per axis). This module draws
the same figures as plain SVG text in a few milliseconds each: the subset of
the :class:`matplotlib.axes.Axes` calls the sections use (``scatter``,
``plot``, ``axhline``, ``fill_between``, ``barh``, ``set_yticks``,
``set_xscale("log")``, labels, titles, ``legend``, ``grid``), so the same
helpers of :mod:`.figures` draw on either. Text stays ``<text>`` (the
browser test measures every label); sizes are in points (72 per inch), and
the margins are reserved from a conservative estimate of each label's width
(``CHAR_EM`` em per character) so that no label leaves its figure.
Same data, same bytes: coordinates are printed at 0.1 pt, nothing else
varies. 3-D figures stay with matplotlib (:func:`.figures.panels`).
"""

from __future__ import annotations

import hashlib
import html
import math

import numpy as np

PT_PER_IN = 72.0
CHAR_EM = 0.62          # width of a character in em, a little above DejaVu Sans' digits (0.636 at most)
TICK_PT, LABEL_PT, LEGEND_PT = 7.5, 8.5, 7.0
N_TICKS = 6             # aimed-for ticks per axis (5 to 8 shown)
MARGIN = 0.05           # of the data range on each side, as matplotlib's default
DENSE_POINTS = 400      # a scatter of more points places one marker at every vertex of a path (11 bytes a point)
TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
         "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def svg_color(value, index: int = 0) -> str:
    """A matplotlib colour spec among those the report uses (``C3``, ``#rrggbb``, grey ``"0.3"``) as SVG."""
    if value is None:
        return TAB10[index % 10]
    text = str(value)
    if text.startswith("C") and text[1:].isdigit():
        return TAB10[int(text[1:]) % 10]
    try:
        grey = float(text)
    except ValueError:
        return text
    level = round(255 * min(max(grey, 0.0), 1.0))
    return f"#{level:02x}{level:02x}{level:02x}"


def text_width(text: str, size_pt: float) -> float:
    return CHAR_EM * size_pt * len(text)


def nice_ticks(lo: float, hi: float, n: int = N_TICKS) -> np.ndarray:
    """Ticks at round multiples (1, 2, 2.5, 5 times a power of ten) inside ``[lo, hi]``."""
    span = hi - lo
    raw = span / max(n - 1, 1)
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * power >= raw * (1 - 1e-9))
    first = math.ceil(lo / step - 1e-9)
    ticks = (first + np.arange(int(math.floor(hi / step + 1e-9)) - first + 1)) * step
    return np.where(np.abs(ticks) < 1e-9 * step, 0.0, ticks)


def tick_labels(ticks: np.ndarray) -> list:
    """The shortest fixed-point labels that tell the ticks apart (``g`` for very large or small)."""
    if ticks.size == 0:
        return []
    big = float(np.max(np.abs(ticks)))
    step = float(np.min(np.diff(ticks))) if ticks.size > 1 else max(big, 1.0)
    if big >= 1e5 or (0 < big < 1e-3):
        return [f"{t:.3g}".replace("-", "\u2212") for t in ticks]
    decimals = max(0, -int(math.floor(math.log10(step) + 1e-9)))
    while decimals < 8 and np.max(np.abs(np.round(ticks, decimals) - ticks)) > 1e-6 * step:
        decimals += 1  # 0.025 needs three decimals, not two
    return [f"{t:.{decimals}f}".replace("-", "\u2212") for t in ticks]


class Axes:
    """One panel: what was drawn on it, turned into SVG by :class:`Figure`."""

    def __init__(self):
        self.items, self.xs, self.ys = [], [], []
        self.xlabel = self.ylabel = self.title = ""
        self.title_style = {}
        self.xscale = "linear"
        self.yticks = None
        self.grid_axes, self.grid_alpha = "", 0.3
        self.legend_args = None
        self.visible = True
        self._auto = 0

    # ----- matplotlib's calls -------------------------------------------------------------
    def scatter(self, x, y, s=20, color=None, alpha=1.0, linewidths=None, label=None, facecolors=None,
                edgecolors=None, marker="o", **_):
        x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
        c = svg_color(color, self._next()) if color is not None or facecolors is None else None
        self.items.append({"kind": "scatter", "x": x, "y": y, "size": math.sqrt(s), "alpha": alpha,
                           "fill": None if facecolors == "none" else c, "marker": marker, "label": label,
                           "edge": svg_color(edgecolors) if edgecolors is not None else c,
                           "lw": 1.0 if linewidths is None else linewidths})
        self._extend(x, y)

    def plot(self, x, y, color=None, lw=1.5, label=None, **_):
        x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
        self.items.append({"kind": "line", "x": x, "y": y, "color": svg_color(color, self._next()),
                           "lw": lw, "label": label})
        self._extend(x, y)

    def axhline(self, y, color="0.3", lw=1.0, **_):
        self.items.append({"kind": "hline", "y": float(y), "color": svg_color(color), "lw": lw})
        self.ys.append(np.array([float(y)]))

    def fill_between(self, x, y1, y2, color=None, alpha=0.2, **_):
        x, y1, y2 = (np.asarray(v, float).ravel() for v in (x, y1, y2))
        self.items.append({"kind": "band", "x": x, "y1": y1, "y2": y2, "color": svg_color(color),
                           "alpha": alpha})
        self._extend(np.concatenate([x, x]), np.concatenate([y1, y2]))

    def barh(self, y, width, color=None, **_):
        y, width = np.asarray(y, float), np.asarray(width, float)
        colors = color if isinstance(color, (list, tuple)) else [color] * y.size
        self.items.append({"kind": "barh", "y": y, "w": width, "colors": [svg_color(c) for c in colors]})
        self._extend(width, np.concatenate([y - 0.5, y + 0.5]))

    def set_yticks(self, positions, labels=None, fontsize=None):
        self.yticks = (np.asarray(positions, float), [str(v) for v in labels] if labels is not None else None)

    def set_xscale(self, scale):
        self.xscale = scale

    def set_xlabel(self, text):
        self.xlabel = str(text)

    def set_ylabel(self, text):
        self.ylabel = str(text)

    def set_title(self, text, fontsize=9, color=None, **_):
        self.title, self.title_style = str(text), {"size": float(fontsize), "color": color}

    def grid(self, alpha=0.3, axis="both", **_):
        self.grid_axes, self.grid_alpha = {"both": "xy"}.get(axis, axis), alpha

    def legend(self, fontsize=LEGEND_PT, title=None, markerscale=1.0, **_):
        self.legend_args = {"size": float(fontsize), "title": title, "markerscale": markerscale}

    def set_visible(self, visible):
        self.visible = bool(visible)

    # ----- helpers ----------------------------------------------------------------------
    def _next(self) -> int:
        self._auto += 1
        return self._auto - 1

    def _extend(self, x, y):
        self.xs.append(x)
        self.ys.append(y)


def _limits(parts, log: bool = False):
    v = np.concatenate(parts) if parts else np.array([0.0, 1.0])
    v = v[np.isfinite(v) & ((v > 0) if log else True)]
    if v.size == 0:
        return (1.0, 10.0) if log else (0.0, 1.0)
    lo, hi = float(v.min()), float(v.max())
    if log:
        lo, hi = math.log10(lo), math.log10(hi)
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):
        pad = 0.5 if log else max(0.05 * abs(hi), 1e-3)
        lo, hi = lo - pad, hi + pad
    pad = MARGIN * (hi - lo)
    return lo - pad, hi + pad


def fmt_pt(v: float) -> str:
    return f"{v:.1f}"


class Figure:
    """A grid of :class:`Axes` of ``PANEL`` inches each; :meth:`to_svg` writes it."""

    def __init__(self, nrows: int, ncols: int, panel_in):
        self.nrows, self.ncols = nrows, ncols
        self.size_in = (panel_in[0] * ncols, panel_in[1] * nrows)
        self.axes = [Axes() for _ in range(nrows * ncols)]

    def set_size_inches(self, width, height):
        self.size_in = (float(width), float(height))

    def to_svg(self, salt: str = "") -> str:
        """The figure as one ``<svg class="fig">`` element.

        ``salt`` seeds the ids of its dot markers, so that figures on one page never
        share an id while the same figure always gets the same ones.
        """
        digest = hashlib.sha256(salt.encode("utf-8")).hexdigest()[:12]
        dense = (i for ax in self.axes for i in ax.items if i["kind"] == "scatter"
                 and len(i["x"] if "x" in i else i["p"]) > DENSE_POINTS)
        for n, item in enumerate(dense):
            item["marker_id"] = f"dot-{digest}-{n}"
        w, h = self.size_in[0] * PT_PER_IN, self.size_in[1] * PT_PER_IN
        cw, ch = w / self.ncols, h / self.nrows
        out = [f'<svg class="fig" width="{fmt_pt(w)}pt" height="{fmt_pt(h)}pt" viewBox="0 0 {fmt_pt(w)} {fmt_pt(h)}" '
               f'font-family="DejaVu Sans, Arial, sans-serif">',
               f'<rect width="{fmt_pt(w)}" height="{fmt_pt(h)}" fill="#ffffff"/>']
        for i, ax in enumerate(self.axes):
            if ax.visible:
                out.append(self.panel_svg(ax, (i % self.ncols) * cw, (i // self.ncols) * ch, cw, ch))
        out.append("</svg>")
        return "\n".join(out)

    @staticmethod
    def panel_svg(ax, x0: float, y0: float, w: float, h: float) -> str:
        """One panel in the box ``(x0, y0, w, h)`` (pt)."""
        return _panel_svg(ax, x0, y0, w, h)


def panels(n: int, ncols: int = 3, panel_in=(3.6, 2.7)):
    """A figure of ``n`` panels in rows of ``ncols``; returns ``(fig, axes)`` (unused panels hidden)."""
    ncols = max(1, min(ncols, n))
    nrows = -(-n // ncols)
    fig = Figure(nrows, ncols, panel_in)
    for ax in fig.axes[n:]:
        ax.set_visible(False)
    return fig, fig.axes[:n]


def wrap(text: str, width_pt: float, size_pt: float) -> list:
    """Lines of ``text`` no wider than ``width_pt`` (words kept whole)."""
    lines, line = [], ""
    for word in text.split():
        trial = f"{line} {word}".strip()
        if line and text_width(trial, size_pt) > width_pt:
            lines.append(line)
            line = word
        else:
            line = trial
    return lines + ([line] if line else [])


def text_svg(x, y, s, size, anchor="middle", rotate=False, fill="#222222", weight=None) -> str:
    rot = f' transform="rotate(-90 {fmt_pt(x)} {fmt_pt(y)})"' if rotate else ""
    bold = f' font-weight="{weight}"' if weight else ""
    return (f'<text x="{fmt_pt(x)}" y="{fmt_pt(y)}" font-size="{size:g}" text-anchor="{anchor}" fill="{fill}"{bold}{rot}>'
            f"{html.escape(s, quote=False)}</text>")


def _panel_svg(ax: Axes, x0: float, y0: float, w: float, h: float) -> str:
    """One panel in the box ``(x0, y0, w, h)`` (pt): margins reserved for its labels, then the plot."""
    log = ax.xscale == "log"
    xlo, xhi = _limits(ax.xs, log)
    ylo, yhi = _limits(ax.ys)
    if ax.yticks is not None:
        ylo, yhi = min(ylo, float(ax.yticks[0].min()) - 0.6), max(yhi, float(ax.yticks[0].max()) + 0.6)
    if log:
        xt = np.arange(math.ceil(xlo), math.floor(xhi) + 1, dtype=float)
        xt = xt[:: max(1, -(-xt.size // 6))]
        xl = [f"1e{int(t)}".replace("-", "\u2212") for t in xt]
    else:
        xt = nice_ticks(xlo, xhi)
        xl = tick_labels(xt)
    if ax.yticks is not None:
        yt, yl = ax.yticks[0], ax.yticks[1] or tick_labels(ax.yticks[0])
    else:
        yt = nice_ticks(ylo, yhi)
        yl = tick_labels(yt)
    ytick_pt = TICK_PT if ax.yticks is None or ax.yticks[1] is None else 6.5
    title_pt = ax.title_style.get("size", 9.0)
    title_lines = wrap(ax.title, w - 8, title_pt) if ax.title else []
    left = 6 + max((text_width(s, ytick_pt) for s in yl), default=0) + 4 + (LABEL_PT + 4 if ax.ylabel else 0)
    right = 6 + 0.5 * text_width(xl[-1], TICK_PT) if xl else 8
    top = 6 + 1.25 * title_pt * len(title_lines)
    bottom = 6 + TICK_PT + 4 + (LABEL_PT + 4 if ax.xlabel else 0)
    px, py, pw, ph = x0 + left, y0 + top, max(w - left - right, 10.0), max(h - top - bottom, 10.0)

    def sx(v):
        v = np.log10(np.maximum(v, 10.0 ** xlo)) if log else np.asarray(v, float)
        return px + (v - xlo) / (xhi - xlo) * pw

    def sy(v):
        return py + ph - (np.asarray(v, float) - ylo) / (yhi - ylo) * ph

    out = [f'<g><rect x="{fmt_pt(px)}" y="{fmt_pt(py)}" width="{fmt_pt(pw)}" height="{fmt_pt(ph)}" fill="none" '
           f'stroke="#444444" stroke-width="0.8"/>']
    xpos = px + (xt - xlo) / (xhi - xlo) * pw if log else sx(xt)
    out += _ticks_svg(ax, xpos[(xpos >= px - 0.01) & (xpos <= px + pw + 0.01)],
                      [s for s, p in zip(xl, xpos) if px - 0.01 <= p <= px + pw + 0.01], sy(yt), yl,
                      (px, py, pw, ph), ytick_pt)
    for item in ax.items:
        out.append(DRAW[item["kind"]](item, sx, sy, (px, py, pw, ph)))
    for k, line in enumerate(title_lines):
        out.append(text_svg(x0 + w / 2, y0 + 4 + title_pt * (1 + 1.25 * k) - 1, line, title_pt,
                         fill=svg_color(ax.title_style.get("color") or "#222222")))
    if ax.xlabel:
        out.append(text_svg(px + pw / 2, y0 + h - 5, ax.xlabel, _fit(ax.xlabel, LABEL_PT, w - 8)))
    if ax.ylabel:
        out.append(text_svg(x0 + 4 + LABEL_PT, py + ph / 2, ax.ylabel, _fit(ax.ylabel, LABEL_PT, ph + top + bottom - 8),
                         rotate=True))
    if ax.legend_args is not None:
        out.append(legend_svg(ax, (px, py, pw, ph)))
    out.append("</g>")
    return "\n".join(s for s in out if s)


def _fit(text: str, size: float, room: float) -> float:
    """The font size at which ``text`` fits ``room`` points (``size`` at most)."""
    return round(min(size, room / max(CHAR_EM * len(text), 1e-9)), 2)


def _ticks_svg(ax, xpos, xl, ypos, yl, box, ytick_pt) -> list:
    px, py, pw, ph = box
    out, grid = [], []
    for p, s in zip(xpos, xl):
        out.append(f'<path d="M{fmt_pt(p)} {fmt_pt(py + ph)}v3" stroke="#444444" stroke-width="0.8"/>')
        out.append(text_svg(p, py + ph + 4 + TICK_PT, s, TICK_PT))
        if "x" in ax.grid_axes:
            grid.append(f"M{fmt_pt(p)} {fmt_pt(py)}V{fmt_pt(py + ph)}")
    for p, s in zip(ypos, yl):
        if py - 0.01 <= p <= py + ph + 0.01:
            out.append(f'<path d="M{fmt_pt(px)} {fmt_pt(p)}h-3" stroke="#444444" stroke-width="0.8"/>')
            out.append(text_svg(px - 5, p + 0.35 * ytick_pt, s, ytick_pt, anchor="end"))
            if "y" in ax.grid_axes:
                grid.append(f"M{fmt_pt(px)} {fmt_pt(p)}H{fmt_pt(px + pw)}")
    if grid:
        out.insert(0, f'<path d="{"".join(grid)}" stroke="#b0b0b0" stroke-opacity="{ax.grid_alpha:g}" '
                      'stroke-width="0.8" fill="none"/>')
    return out


def scatter_svg(item, sx, sy, box) -> str:
    ok = np.isfinite(item["x"]) & np.isfinite(item["y"])
    xs, ys, d = sx(item["x"][ok]), sy(item["y"][ok]), item["size"]
    if item["marker"] == "x":
        r = 0.5 * d
        path = "".join(f"M{fmt_pt(x - r)} {fmt_pt(y - r)}l{fmt_pt(d)} {fmt_pt(d)}m0 {fmt_pt(-d)}l{fmt_pt(-d)} {fmt_pt(d)}" for x, y in zip(xs, ys))
        return f'<path d="{path}" stroke="{item["edge"]}" stroke-width="1" fill="none"/>'
    if item["fill"] is None:  # hollow rings (outliers)
        r = 0.5 * d
        path = "".join(f"M{fmt_pt(x - r)} {fmt_pt(y)}a{fmt_pt(r)} {fmt_pt(r)} 0 1 0 {fmt_pt(d)} 0a{fmt_pt(r)} {fmt_pt(r)} 0 1 0 {fmt_pt(-d)} 0"
                       for x, y in zip(xs, ys))
        return f'<path d="{path}" stroke="{item["edge"]}" stroke-width="{item["lw"]:g}" fill="none"/>'
    if item.get("marker_id"):
        return _dense_dots_svg(item, xs, ys, d)
    # filled dots as two half-circle arcs each (round-capped zero-length strokes are smaller, but
    # Chromium leaves some of them out when it paints a scaled page)
    r = f"{0.5 * d:.2g}"
    dot = f"a{r} {r} 0 1 0 {d:.2g} 0a{r} {r} 0 1 0 -{d:.2g} 0"
    path = "".join(f"M{fmt_pt(x - 0.5 * d)} {fmt_pt(y)}{dot}" for x, y in zip(xs, ys))
    return f'<path d="{path}" fill="{item["fill"]}" fill-opacity="{item["alpha"]:g}" stroke="none"/>'


def _dense_dots_svg(item, xs, ys, d) -> str:
    """Many filled dots: one circle marker drawn at every vertex of an invisible path."""
    ident, r = item["marker_id"], 0.5 * d
    marker = (f'<defs><marker id="{ident}" markerUnits="userSpaceOnUse" markerWidth="{d:.2g}" '
              f'markerHeight="{d:.2g}" refX="{r:.2g}" refY="{r:.2g}" overflow="visible">'
              f'<circle cx="{r:.2g}" cy="{r:.2g}" r="{r:.2g}" fill="{item["fill"]}" '
              f'fill-opacity="{item["alpha"]:g}"/></marker></defs>')
    if xs.size == 0:
        return ""
    vertices = " ".join(f"{fmt_pt(x)} {fmt_pt(y)}" for x, y in zip(xs, ys))
    url = f"url(#{ident})"
    return (f'{marker}<path d="M{vertices}" fill="none" stroke="none" marker-start="{url}" '
            f'marker-mid="{url}" marker-end="{url}"/>')


def runs(mask):
    """``(start, stop)`` of every run of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return zip(edges[::2], edges[1::2])


def _line_svg(item, sx, sy, box) -> str:
    x, y = item["x"], item["y"]
    path = []
    for a, b in runs(np.isfinite(x) & np.isfinite(y)):
        pts = [f"{fmt_pt(u)} {fmt_pt(v)}" for u, v in zip(sx(x[a:b]), sy(y[a:b]))]
        path.append("M" + "L".join(pts))
    return (f'<path d="{"".join(path)}" stroke="{item["color"]}" stroke-width="{item["lw"]:g}" fill="none" '
            'stroke-linejoin="round"/>') if path else ""


def _band_svg(item, sx, sy, box) -> str:
    x, y1, y2 = item["x"], item["y1"], item["y2"]
    path = []
    for a, b in runs(np.isfinite(x) & np.isfinite(y1) & np.isfinite(y2)):
        upper = [f"{fmt_pt(u)} {fmt_pt(v)}" for u, v in zip(sx(x[a:b]), sy(y2[a:b]))]
        lower = [f"{fmt_pt(u)} {fmt_pt(v)}" for u, v in zip(sx(x[a:b])[::-1], sy(y1[a:b])[::-1])]
        path.append("M" + "L".join(upper + lower) + "Z")
    return (f'<path d="{"".join(path)}" fill="{item["color"]}" fill-opacity="{item["alpha"]:g}" stroke="none"/>'
            if path else "")


def _hline_svg(item, sx, sy, box) -> str:
    px, _, pw, _ = box
    return (f'<path d="M{fmt_pt(px)} {fmt_pt(float(sy(item["y"])))}h{fmt_pt(pw)}" stroke="{item["color"]}" '
            f'stroke-width="{item["lw"]:g}"/>')


def _barh_svg(item, sx, sy, box) -> str:
    px = box[0]
    out = []
    for y, w, c in zip(item["y"], item["w"], item["colors"]):
        if np.isfinite(w):
            top, bottom, right = float(sy(y + 0.4)), float(sy(y - 0.4)), float(sx(np.array([w]))[0])
            out.append(f'<rect x="{fmt_pt(px)}" y="{fmt_pt(top)}" width="{fmt_pt(max(right - px, 0.0))}" '
                       f'height="{fmt_pt(bottom - top)}" fill="{c}"/>')
    return "".join(out)


DRAW = {"scatter": scatter_svg, "line": _line_svg, "band": _band_svg, "hline": _hline_svg, "barh": _barh_svg}


def legend_svg(ax: Axes, box) -> str:
    """The labelled items in a box at the upper right of the plot (inside it)."""
    entries = [i for i in ax.items if i.get("label")]
    if not entries:
        return ""
    args = ax.legend_args
    size = args["size"]
    rows = ([args["title"]] if args["title"] else []) + [str(i["label"]) for i in entries]
    px, py, pw, ph = box
    width = min(max(text_width(r, size) for r in rows) + 26, pw - 4)
    height = 1.35 * size * len(rows) + 6
    x, y = px + pw - width - 3, py + 3
    out = [f'<rect x="{fmt_pt(x)}" y="{fmt_pt(y)}" width="{fmt_pt(width)}" height="{fmt_pt(height)}" fill="#ffffff" '
           'fill-opacity="0.85" stroke="#cccccc" stroke-width="0.6"/>']
    row = 0
    if args["title"]:
        out.append(text_svg(x + width / 2, y + 3 + 1.1 * size, str(args["title"]), size))
        row = 1
    for item in entries:
        cy = y + 3 + 1.35 * size * (row + 0.5) + 1
        if item["kind"] == "line":
            out.append(f'<path d="M{fmt_pt(x + 4)} {fmt_pt(cy)}h14" stroke="{item["color"]}" stroke-width="{item["lw"]:g}"/>')
        else:
            d = min(item["size"] * args["markerscale"], 10.0)
            if item["fill"] is None:
                out.append(f'<circle cx="{fmt_pt(x + 11)}" cy="{fmt_pt(cy)}" r="{fmt_pt(d / 2)}" fill="none" '
                           f'stroke="{item["edge"]}" stroke-width="{item["lw"]:g}"/>')
            else:
                out.append(f'<circle cx="{fmt_pt(x + 11)}" cy="{fmt_pt(cy)}" r="{fmt_pt(d / 2)}" fill="{item["fill"] or item["edge"]}" '
                           f'fill-opacity="{item["alpha"]:g}"/>')
        out.append(text_svg(x + 22, cy + 0.35 * size, str(item["label"]), size, anchor="start"))
        row += 1
    return "".join(out)
