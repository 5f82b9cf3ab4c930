"""One report section per QA document, rendered by its model family's module.

Each model family has its renderer (seed 000 Fig. 5-7 for the sails, Fig.
10-11 for the foils, Fig. 15 for the hull; the response-surface candidates;
the vortex-lattice twist rates), found in :data:`RENDERERS` by the family
name (the QA key's first part). A renderer draws what its QA document holds
and records what it lacks in :attr:`Section.missing`, so a document from an
older or newer stage still renders. A document of a family nobody knows, or
one whose layout a renderer does not understand, goes to :func:`render_generic`
(every number it holds, arrays drawn against the first array beside them).
"""

from __future__ import annotations

from .aero import render_aero
from .common import Section, fit_metrics
from .foil import render_foil
from .generic import render_generic
from .hull import render_hull
from .surface import render_surface
from .twist import render_twist

__all__ = ["RENDERERS", "Section", "fit_metrics", "render"]

RENDERERS = {"aero": render_aero, "foil": render_foil, "hull": render_hull, "surface": render_surface,
             "twist": render_twist}


def render(pack, key: str) -> Section:
    """The section of QA document ``key``: its family's renderer, or the generic one."""
    qa = pack.qa(key)
    family = key.split("/")[0]
    renderer = RENDERERS.get(family)
    if renderer is None:
        return render_generic(pack, key, qa)
    try:
        sec = renderer(pack, key, qa)
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        # A layout this renderer does not know (an older or newer stage): show what is there.
        sec = render_generic(pack, key, qa, why=f"the {family} renderer could not read this QA document "
                                                f"({type(exc).__name__}: {exc}); every number it holds is "
                                                "listed instead")
        sec.missing.append(f"{family} layout: {type(exc).__name__}: {exc}")
        return sec
    notes = qa.get("notes")
    if isinstance(notes, list) and notes:
        sec.notes = [str(n) for n in notes]
        sec.h("Notes of the stage")
        sec.items(sec.notes)
    return sec
