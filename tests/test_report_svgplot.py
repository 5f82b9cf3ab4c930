"""The report's hand-written SVG figures: ticks, labels and the data-to-page transform against arithmetic."""

from __future__ import annotations

import re

import numpy as np
import pytest

from coefpack.pipeline.report import figures as fg
from coefpack.pipeline.report import svgplot


@pytest.mark.parametrize("lo, hi", [(0.0, 1.0), (-0.0031, 0.0071), (0.37, 2.41), (8.0, 45.0), (-250.0, 800.0),
                                    (1e5, 3.2e5), (0.0195, 0.0361)])
def test_ticks_are_round_inside_the_range_and_their_labels_read_back_as_the_ticks(lo, hi):
    ticks = svgplot.nice_ticks(lo, hi)
    assert 4 <= ticks.size <= 9 and ticks.min() >= lo - 1e-12 and ticks.max() <= hi + 1e-12
    step = np.diff(ticks)
    assert np.allclose(step, step[0])
    mantissa = step[0] / 10.0 ** np.floor(np.log10(step[0]))
    assert min(abs(mantissa - m) for m in (1.0, 2.0, 2.5, 5.0, 10.0)) < 1e-9
    labels = svgplot.tick_labels(ticks)
    back = np.array([float(s.replace("\u2212", "-")) for s in labels])
    assert np.allclose(back, ticks, rtol=1e-2 if abs(ticks).max() >= 1e5 else 0, atol=1e-6 * step[0])
    assert len(set(labels)) == len(labels)


def test_quarter_steps_get_the_decimals_they_need():
    assert svgplot.tick_labels(np.array([0.0, 0.025, 0.05, 0.075])) == ["0.000", "0.025", "0.050", "0.075"]


def _dots(svg: str):
    """Centres of the filled dots of the figure's first scatter, in page points."""
    d = re.search(r'<path d="(M[^"]*a[^"]*)" fill="#1f77b4"', svg).group(1)
    starts = re.findall(r"M([-0-9.]+) ([-0-9.]+)a([0-9.]+)", d)
    return np.array([(float(x) + float(r), float(y)) for x, y, r in starts])


def test_points_land_where_the_axes_put_them():
    x = np.array([0.0, 1.0, 2.0, 5.0])
    y = np.array([3.0, -1.0, 0.5, 2.0])
    fig, (ax,) = fg.panels2d(1, ncols=1)
    fg.data_and_curve(ax, x, y, xlabel="x (m)", ylabel="y (N)")
    svg = fig.to_svg("t")
    page = _dots(svg)
    # the map from data to page is affine in each axis, y pointing down
    for k, v in ((0, x), (1, y)):
        slope, icpt = np.polyfit(v, page[:, k], 1)
        np.testing.assert_allclose(page[:, k], slope * v + icpt, atol=0.08)  # printed at 0.1 pt
        assert (slope > 0) == (k == 0)
    box = [float(v) for v in re.search(r'<g><rect x="([0-9.]+)" y="([0-9.]+)" width="([0-9.]+)" '
                                       r'height="([0-9.]+)"', svg).groups()]
    assert np.all(page[:, 0] > box[0]) and np.all(page[:, 0] < box[0] + box[2])
    assert np.all(page[:, 1] > box[1]) and np.all(page[:, 1] < box[1] + box[3])
    assert fig.to_svg("t") == svg                                      # same figure, same bytes


def test_every_label_is_text_and_a_long_title_is_wrapped_inside_the_figure():
    fig, axes = fg.panels2d(2, ncols=2)
    long_title = "the line is sail set 'upwind's: this set has too few points in the linear range"
    for ax in axes:
        fg.residuals(ax, [1.0, 2.0, 3.0], [0.1, -0.2, 0.05], "AWA (deg)", "cl residual")
        ax.set_title(long_title, fontsize=9)
    svg = fig.to_svg("t")
    texts = re.findall(r"<text ([^>]*)>([^<]*)</text>", svg)
    words = " ".join(t for _, t in texts)
    assert "AWA (deg)" in words and "cl residual" in words and "linear range" in words
    width = float(re.search(r'viewBox="0 0 ([0-9.]+) ', svg).group(1))
    for attrs, text in texts:
        x = float(re.search(r'x="([-0-9.]+)"', attrs).group(1))
        size = float(re.search(r'font-size="([0-9.]+)"', attrs).group(1))
        anchor = re.search(r'text-anchor="(\w+)"', attrs).group(1)
        half = 0.5 * svgplot.text_width(text, size)
        lo, hi = {"middle": (x - half, x + half), "end": (x - 2 * half, x), "start": (x, x + 2 * half)}[anchor]
        if "rotate" not in attrs:
            assert -0.5 <= lo and hi <= width + 0.5, text


def test_a_dense_scatter_is_one_marker_path_with_a_vertex_per_point_and_ids_salted_per_figure():
    rng = np.random.default_rng(3)
    x, y = rng.normal(size=1000), rng.normal(size=1000)

    def draw(salt):
        fig, (ax,) = fg.panels2d(1, ncols=1)
        fg.residuals(ax, x, y, "x", "r")
        return fig.to_svg(salt)

    a, b = draw("one"), draw("two")
    ids = re.findall(r'<marker id="([^"]+)"', a)
    assert len(ids) == 1 and ids != re.findall(r'<marker id="([^"]+)"', b)
    assert a == draw("one")
    d = re.search(r'<path d="M([^"]*)" fill="none" stroke="none" marker-start="url\(#' + ids[0], a).group(1)
    v = np.array(d.split(), float).reshape(-1, 2)
    assert v.shape == (1000, 2)
    # the vertices are the points: the same affine map as the axes' (to the 0.1 pt they are printed at)
    for k, data in ((0, x), (1, y)):
        slope, icpt = np.polyfit(data, v[:, k], 1)
        np.testing.assert_allclose(v[:, k], slope * data + icpt, atol=0.08)


def test_3d_points_project_as_the_view_says_and_facets_are_painted_far_to_near():
    from coefpack.pipeline.report import svgplot3d

    rng = np.random.default_rng(4)
    p = rng.uniform(0.0, 1.0, (12, 3)) * [2.0, 5.0, 3.0]
    fig, (ax,) = fg.panels3d(1, ncols=1)
    ax.scatter(p[:, 0], p[:, 1], p[:, 2], color="#1f77b4", s=9)
    ax.view_init(elev=0.0, azim=-90.0)       # eye on -y: screen right is +x, screen up is +z
    page = _dots(fig.to_svg("t"))
    for k, data, sign in ((0, p[:, 0], 1.0), (1, p[:, 2], -1.0)):
        slope, icpt = np.polyfit(data, page[:, k], 1)
        np.testing.assert_allclose(page[:, k], slope * data + icpt, atol=0.08)
        assert np.sign(slope) == sign
    # a tilted plane z = x seen from above the +x side: the facets come far (low x) to near (high x)
    x, y = np.meshgrid(np.linspace(0, 1, 6), np.linspace(0, 1, 4))
    fig, (ax,) = fg.panels3d(1, ncols=1)
    ax.plot_surface(x, y, x, alpha=0.6)
    ax.view_init(elev=30.0, azim=0.0)
    svg = fig.to_svg("t")
    fills = re.findall(r'Z" fill="(#[0-9a-f]{6})" fill-opacity', svg)
    assert len(fills) == 5 * 3
    order = [svgplot3d.viridis([v])[0] for v in (0.1, 0.3, 0.5, 0.7, 0.9)]
    assert [fills[3 * i] for i in range(5)] == order        # colour by height = x, far first
    assert svgplot3d.viridis([0.0, 1.0]) == ["#440154", "#fde725"]
