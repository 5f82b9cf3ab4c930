"""The VPP's sailing modes (regimes): each mode's inequality constraints on the force model's outputs.

Split from :mod:`coefpack.vpp.solve` (which re-exports :data:`MODES`): one idea per module.
"""

from __future__ import annotations

#: Hull immersion scale of the regime constraints, m.
_IMMERSION_SCALE_M = 0.1


def _flying(out):
    """Both hull bottoms at or above the water: no buoyancy."""
    return [("", -out["hull_immersion_lee_m"] / _IMMERSION_SCALE_M),
            ("", -out["hull_immersion_wind_m"] / _IMMERSION_SCALE_M)]


def _displacement(out):
    """The platform's centreline at the hulls at or below the water: at least one hull wet."""
    return [("", 0.5 * (out["hull_immersion_lee_m"] + out["hull_immersion_wind_m"]) / _IMMERSION_SCALE_M)]


#: Sailing modes (regimes): their inequality constraints and whether their starts fly (:func:`start_points`).
MODES = {"flying": _flying, "displacement": _displacement}
