"""Smooth analytic model of an AC75 trim sweep (seed 001 sec. 6.2).

Inputs: ``awa_deg`` and the dimensionless trim sliders in [0, 1] of seed 001:
main traveller ``m_tv``, main head rotation ``m_hr``, jib traveller ``j_tv``,
jib head rotation ``j_hr``.  Outputs: the six force and moment coefficients
``cfx, cfy, cfz, cmx, cmy, cmz`` in boat axes (x forward, y to port, z up,
wind from starboard), normalized by ``q A_ref`` and ``q A_ref L_ref``.

Model (noise-free, like a panel code: the response surface must reproduce the
points):

* total lift and drag coefficients, perpendicular to / along the apparent wind,
  low-order polynomials in the inputs (:func:`lift_drag`): lift grows with AWA,
  traveller to the centreline (``m_tv``, ``j_tv``) and head rotation (``m_hr``,
  ``j_hr``; less twist); drag is a profile part growing with head camber plus
  the induced part ``cL^2 / (pi AR_eff)``;
* boat-axis forces ``cfx = cL sin(awa) - cD cos(awa)``,
  ``cfy = cL cos(awa) + cD sin(awa)``, ``cfz`` a small jib-slope force;
* moments of these forces acting at a centre of effort ``r_ce`` that moves up
  with ``m_tv`` and ``m_hr`` (seed 001 sec. 7.1), ``cm_o = (r_ce x cf) / L_ref``
  about the VPP origin ``o``;
* the file gives the moments about the panel code's origin ``p``
  (``moment_point_m``): ``cm_p = cm_o + ((o - p) / L_ref) x cf``.

Magnitudes match seed 001 Table 7 (cfx ~0.075, cfy ~0.53, cmx ~ -6.2, cmy ~1,
cmz ~ -0.4 at AWA ~12.6 deg) with ``A_ref = 220 m^2`` and ``L_ref = 1 m``;
then ``q A_ref L_ref cmx`` at AWS 19.5 m/s is about -310 kNm, the seed's
quoted upwind heeling moment.
"""

from __future__ import annotations

import numpy as np

INPUTS = ("awa_deg", "m_tv", "m_hr", "j_tv", "j_hr")
OUTPUTS = ("cfx", "cfy", "cfz", "cmx", "cmy", "cmz")

GRID = {
    "awa_deg": (9.0, 12.0, 15.0, 18.0),  # the AWAs of seed 001 sec. 6.2
    "m_tv": (0.0, 0.25, 0.5, 0.75, 1.0),
    "m_hr": (0.0, 0.25, 0.5, 0.75, 1.0),
    "j_tv": (0.0, 0.25, 0.5, 0.75, 1.0),
    "j_hr": (0.0, 0.25, 0.5, 0.75, 1.0),
}

REFERENCE_AREA_M2 = 220.0
REFERENCE_LENGTH_M = 1.0
MOMENT_POINT_M = (3.0, 0.2, -1.2)  #: panel-code origin: moments in the file are about it
VPP_ORIGIN_M = (0.0, 0.0, 0.0)

#: polynomial coefficients; ``a = awa_deg - 12``
COEFFS = {
    "cl": {"1": 0.40, "a": 0.030, "a2": -0.0006, "m_tv": 0.10, "m_tv2": -0.03, "m_hr": 0.05,
           "j_tv": 0.05, "j_tv2": -0.015, "j_hr": 0.03, "m_tv*m_hr": 0.02, "a*m_tv": 0.002},
    "cd_profile": {"1": 0.030, "m_hr": 0.006, "j_tv": 0.003, "j_hr": 0.002, "a": 0.0004},
    "ar_eff": 8.0,
    "cfz": {"1": 0.025, "j_tv": 0.008, "j_hr": -0.004, "a": 0.0005},
    "z_ce_m": {"1": 11.0, "m_tv": 0.8, "m_hr": 0.9, "j_tv": 0.2, "j_hr": -0.1, "a": 0.02},
    "x_ce_m": {"1": -0.6, "m_tv": -0.3, "j_tv": 0.1, "a": -0.01},
    "y_ce_m": {"1": 0.15},
}


def _poly(c, awa_deg, m_tv, m_hr, j_tv, j_hr):
    a = np.asarray(awa_deg, dtype=float) - 12.0
    terms = {
        "1": np.ones_like(a), "a": a, "a2": a * a,
        "m_tv": m_tv, "m_tv2": m_tv * m_tv, "m_hr": m_hr,
        "j_tv": j_tv, "j_tv2": j_tv * j_tv, "j_hr": j_hr,
        "m_tv*m_hr": m_tv * m_hr, "a*m_tv": a * m_tv,
    }
    return sum(v * np.asarray(terms[k], dtype=float) for k, v in c.items())


def lift_drag(awa_deg, m_tv, m_hr, j_tv, j_hr):
    """Total lift and drag coefficients ``(cL, cD)`` of main + jib."""
    cl = _poly(COEFFS["cl"], awa_deg, m_tv, m_hr, j_tv, j_hr)
    cd = _poly(COEFFS["cd_profile"], awa_deg, m_tv, m_hr, j_tv, j_hr) + cl**2 / (np.pi * COEFFS["ar_eff"])
    return cl, cd


def forces(awa_deg, m_tv, m_hr, j_tv, j_hr):
    """Boat-axis force coefficients, array (..., 3)."""
    cl, cd = lift_drag(awa_deg, m_tv, m_hr, j_tv, j_hr)
    a = np.radians(np.asarray(awa_deg, dtype=float))
    cfx = cl * np.sin(a) - cd * np.cos(a)
    cfy = cl * np.cos(a) + cd * np.sin(a)
    cfz = _poly(COEFFS["cfz"], awa_deg, m_tv, m_hr, j_tv, j_hr)
    return np.stack([cfx, cfy, cfz], axis=-1)


def centre_of_effort(awa_deg, m_tv, m_hr, j_tv, j_hr):
    """Centre of effort [m] relative to the VPP origin, array (..., 3)."""
    return np.stack([_poly(COEFFS[k], awa_deg, m_tv, m_hr, j_tv, j_hr) * np.ones_like(np.asarray(awa_deg, float))
                     for k in ("x_ce_m", "y_ce_m", "z_ce_m")], axis=-1)


def coefficients_about(point_m, awa_deg, m_tv, m_hr, j_tv, j_hr):
    """``(cf, cm)`` with the moments about ``point_m``: ``cm = ((r_ce - p)/L) x cf``."""
    cf = forces(awa_deg, m_tv, m_hr, j_tv, j_hr)
    r = centre_of_effort(awa_deg, m_tv, m_hr, j_tv, j_hr) - np.asarray(point_m, dtype=float)
    return cf, np.cross(r / REFERENCE_LENGTH_M, cf)


def transfer_moments(cm, cf, from_point_m, to_point_m):
    """Moment coefficients about ``to_point`` from those about ``from_point``:
    ``cm_to = cm_from + ((from - to) / L) x cf``."""
    d = (np.asarray(from_point_m, dtype=float) - np.asarray(to_point_m, dtype=float)) / REFERENCE_LENGTH_M
    return cm + np.cross(np.broadcast_to(d, np.shape(cf)), cf)


def grid_points():
    """The full grid, C order (last input fastest), shape (n, 5)."""
    mesh = np.meshgrid(*[np.asarray(GRID[k]) for k in INPUTS], indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=-1)
