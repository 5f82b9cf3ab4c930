"""Report figures: inline SVG text (the QA report) or PNG bytes (the diff).

The QA report's figures are drawn by :mod:`.svgplot` (:func:`panels2d`) and
:mod:`.svgplot3d` (:func:`panels3d`), the diff's PNGs by matplotlib (:func:`panels`); the helpers
below (``data_and_curve``, ``parity``, ``residuals``, ``candidate_bars``)
draw on either. matplotlib is imported only when a figure of its own is made.
No pyplot: every figure is a :class:`matplotlib.figure.Figure` with its own
Agg canvas, so nothing depends on (or changes) a global backend, and neither
format carries a timestamp or version metadata (same data, same bytes). The
SVG keeps its text as ``<text>`` elements (``svg.fonttype = "none"``): it
zooms without blur, and the browser test can measure every label.
"""

from __future__ import annotations

import io
import re

import numpy as np

DPI = 80
RASTER_POINTS = 400  # a scatter of more points is drawn as an image inside the SVG
RASTER_DPI = 150     # of those images
PANEL_IN = (3.6, 2.7)  # width, height of one panel, inches (three abreast fill the page's width)
WIDE_IN = (7.0, 4.2)   # one figure alone: half the page would be too small to read
DATA = dict(s=9, color="#1f77b4", alpha=0.7, linewidths=0)
OUTLIER = dict(s=30, facecolors="none", edgecolors="#d62728", linewidths=1.2)
FIT = dict(color="#ff7f0e", lw=1.6)


def panels(n: int, ncols: int = 3, three_d: bool = False):
    """A figure of ``n`` panels in rows of ``ncols``; returns ``(fig, axes)`` (unused panels hidden)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ncols = max(1, min(ncols, n))
    nrows = -(-n // ncols)
    fig = Figure(figsize=(PANEL_IN[0] * ncols, PANEL_IN[1] * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    if three_d:
        axes = [fig.add_subplot(nrows, ncols, i + 1, projection="3d") for i in range(n)]
        return fig, axes
    grid = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in grid[n:]:
        ax.set_visible(False)
    return fig, list(grid[:n])


def panels3d(n: int, ncols: int = 3):
    """A figure of ``n`` 3-D panels in rows of ``ncols`` drawn as SVG directly (:mod:`.svgplot3d`)."""
    from . import svgplot3d

    return svgplot3d.panels(n, ncols=ncols, panel_in=PANEL_IN)


def panels2d(n: int, ncols: int = 3):
    """A figure of ``n`` 2-D panels in rows of ``ncols`` drawn as SVG directly (:mod:`.svgplot`)."""
    from . import svgplot

    return svgplot.panels(n, ncols=ncols, panel_in=PANEL_IN)


def png(fig) -> bytes:
    """The figure as PNG bytes, without metadata (reproducible)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    return buffer.getvalue()


def svg(fig, salt: str) -> str:
    """The figure as an ``<svg>`` element to inline in HTML, with every label inside it.

    ``salt`` seeds the ids of its clip paths and markers, so that figures on one
    page never share an id while the same figure always gets the same ones.
    The XML prolog, the RDF metadata and the namespace declarations are
    dropped: an HTML parser needs none of them inline.
    """
    if hasattr(fig, "to_svg"):  # a figure of .svgplot writes itself
        return fig.to_svg(salt)
    for ax in fig.axes:
        for artist in ax.collections:
            # thousands of markers as SVG paths weigh megabytes: those become one image, labels stay text
            if len(artist.get_offsets()) > RASTER_POINTS:
                artist.set_rasterized(True)
    import matplotlib

    buffer = io.StringIO()
    with matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": salt}):
        # constrained layout keeps 2-D labels inside the figure; 3-D axes place theirs outside
        # their box, so only those figures pay for a second, cropping draw ("tight")
        tight = "tight" if any(ax.name == "3d" for ax in fig.axes) else None
        fig.savefig(buffer, format="svg", bbox_inches=tight, pad_inches=0.06, dpi=RASTER_DPI,
                    metadata={"Date": None})
    text = buffer.getvalue()
    text = text[text.index("<svg"):]
    text = re.sub(r"<metadata>.*?</metadata>\s*", "", text, flags=re.S)
    text = re.sub(r'\s+xmlns(:xlink)?="[^"]*"', "", text)
    return text.replace("<svg", '<svg class="fig"', 1)


def data_and_curve(ax, x, y, x_curve=None, y_curve=None, outliers=None, xlabel="", ylabel="", excluded=None):
    """Raw points, the fitted curve and the flagged points on one axis.

    ``outliers`` is a boolean mask over the points; ``excluded`` an ``(x, y)``
    pair of points left out of the fit (drawn as grey crosses).
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    ax.scatter(x, y, label="data", **DATA)
    if x_curve is not None and y_curve is not None:
        ax.plot(x_curve, y_curve, label="fit", **FIT)
    if outliers is not None and np.any(outliers):
        ax.scatter(x[outliers], y[outliers], label="outlier", **OUTLIER)
    if excluded is not None and len(excluded[0]):
        ax.scatter(excluded[0], excluded[1], marker="x", color="0.5", s=20, label="excluded")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)


def parity(ax, measured, fitted, name: str, outliers=None) -> None:
    """Fitted against measured with the 1:1 line."""
    m, f = np.asarray(measured, float), np.asarray(fitted, float)
    ax.scatter(m, f, **DATA)
    if outliers is not None and np.any(outliers):
        ax.scatter(m[outliers], f[outliers], **OUTLIER)
    both = np.concatenate([m, f])
    lo, hi = float(both.min()), float(both.max())
    ax.plot([lo, hi], [lo, hi], color="0.3", lw=0.8)
    ax.set_xlabel(f"{name} measured")
    ax.set_ylabel(f"{name} fitted")
    ax.set_title(f"parity: {name}", fontsize=9)
    ax.grid(alpha=0.3)


def residuals(ax, x, r, xlabel: str, rlabel: str, outliers=None) -> None:
    """Residuals against one input, with the zero line."""
    x, r = np.asarray(x, float), np.asarray(r, float)
    ax.scatter(x, r, **DATA)
    if outliers is not None and np.any(outliers):
        ax.scatter(x[outliers], r[outliers], **OUTLIER)
    ax.axhline(0.0, color="0.3", lw=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(rlabel)
    ax.grid(alpha=0.3)


def candidate_bars(ax, names, values, chosen: str, title: str) -> None:
    """CV error of each candidate (log scale), the chosen one highlighted."""
    values = np.asarray(values, float)
    # zero CV error (an exact interpolant of exact data) has no log: draw it at the floor
    positive = values[values > 0]
    floor = positive.min() / 10 if positive.size else 1e-300
    shown = np.where(values > 0, values, floor)
    colors = ["#ff7f0e" if n == chosen else "#1f77b4" for n in names]
    ax.barh(np.arange(len(names)), shown, color=colors)
    ax.set_yticks(np.arange(len(names)), labels=list(names), fontsize=7)
    ax.set_xscale("log")
    ax.set_xlabel("CV RMSE")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3, axis="x")
