"""Design of the next runs: the cases that most reduce a fitted model's uncertainty (``coefpack design``).

``coefpack design PACK --model foil/daggerboard --runs 8 --out FILE`` picks
the CFD cases of a foil (D-optimal for its regression's coefficients,
:mod:`.foil`); ``--model aero/upwind`` the tunnel angles of a sail set
(A-optimal for its drag-line slope and its curves at the VPP's angles,
:mod:`.aero`); ``--for vmg --boat B.toml`` weighs a foil's design by the
variance of the boat's VMG optima (A/c-optimal, :mod:`.vmg`). All are
augmentations of the existing runs solved the same way (:mod:`.criteria`:
convex relaxation with cvxpy, rounded, Fedorov exchanges) and written in the
raw-data contract (docs/raw-data.md) with the outputs empty: the file to send
to the CFD team or the tunnel. Beside the design the command reports the
predicted reduction of ``N`` random and ``N`` space-filling (maximin)
candidates. docs/uncertainty.md has the method and the measured figures.
"""

#: True wind speeds of the VMG optima a ``--for vmg`` design weighs, kts (the parser's default).
DEFAULT_TWS_KTS = (6.0, 10.0, 14.0)

# The package's names load on first use (PEP 562): ``coefpack design``'s parser
# (:mod:`.cli`) must not pay for numpy and cvxpy when another command runs.
_EXPORTS = {
    "FOIL_INPUTS": ("foil", "FOIL_INPUTS"), "covariance_reduction": ("foil", "covariance_reduction"),
    "design_foil": ("foil", "design_foil"), "foil_information": ("foil", "foil_information"),
    "grid_candidates": ("foil", "grid_candidates"), "design_aero": ("aero", "design_aero"),
    "maximin": ("criteria", "maximin"), "relaxed_weights": ("criteria", "relaxed_weights"),
    # names of the single-module design before it became a package (tests, bench, examples use them)
    "Information": ("criteria", "DCriterion"), "d_optimal": ("criteria", "optimal"),
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib import import_module

    module, attr = _EXPORTS[name]
    return getattr(import_module(f"{__name__}.{module}"), attr)
