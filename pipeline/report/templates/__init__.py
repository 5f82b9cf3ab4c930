"""The Jinja2 templates of the QA report: ``report.html.j2`` (the page), ``summary.html.j2``, ``blocks.html.j2``.

Autoescaping is on: text from a QA document can never become markup. Only
the figures (SVG written by matplotlib), the style sheet, the status script
and cells marked :class:`~coefpack.pipeline.report.html.Raw` are inserted as
they are.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from ..html import STATUS_SCRIPT, STYLE, Raw, fmt


def _cell(value):
    from markupsafe import Markup

    return Markup(value) if isinstance(value, Raw) else Markup(fmt(value))


@lru_cache(maxsize=1)
def environment():
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(str(Path(__file__).parent)), autoescape=True,
                             undefined=jinja2.StrictUndefined, keep_trailing_newline=True)
    env.filters["cell"] = _cell
    return env


def render_page(template: str, **context) -> str:
    """The page ``template`` renders with ``context`` (the style sheet and status script added)."""
    return environment().get_template(template).render(style=STYLE, script=STATUS_SCRIPT, **context)
