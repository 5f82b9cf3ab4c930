"""Named hooks: what one part of coefpack offers another without the other importing it (ground floor).

The pipeline must not import the VPP (docs/architecture.md), yet ``coefpack
diff --boat`` reports the VMG change the VPP computes. So the VPP's CLI plugin
registers the function here when the pipeline's CLI loads its plugins, and
the diff command asks for it by name. This module imports no part of coefpack.

Hooks in use:

``"diff.vmg_change"``
    ``f(pack_a, pack_b, boat_path, tws_kts) -> list of dict``: the change in
    optimal VMG between two packs (registered by ``coefpack.vpp.cli``).

``"design.vmg_sensitivities"``
    ``f(pack, boat_path, tws_kts, model_key) -> dict``: the gradients of the
    VMG optima by a model's parameters, for ``coefpack design --for vmg``
    (registered by ``coefpack.vpp.cli``).
"""

from __future__ import annotations

from typing import Callable

from .errors import CoefpackError

_HOOKS: dict[str, Callable] = {}


def register(name: str, function: Callable) -> None:
    """Offer ``function`` under ``name`` (a later registration of the same name replaces it)."""
    _HOOKS[name] = function


def hook(name: str, *, needed_for: str) -> Callable:
    """The function registered under ``name``; :class:`CoefpackError` saying what needs it otherwise."""
    if name not in _HOOKS:
        raise CoefpackError(f"{needed_for} needs '{name}', which no part of this coefpack offers "
                            f"(offered: {', '.join(sorted(_HOOKS)) or 'none'})")
    return _HOOKS[name]
