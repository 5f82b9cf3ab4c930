"""Twisted onset flow: the true wind's gradient over height and the apparent-wind twist it makes.

Over the water the true wind grows with height (the atmospheric surface
layer). A sailing boat adds its own speed to it, so the apparent wind the rig
meets turns aft and strengthens with height: *twisted flow*. This module holds
the physics as small pure functions and assembles them into a
:class:`coefpack.panel.solver.OnsetFlow` whose angle and speed vary with the
height of every collocation point, trailing-edge node and bound filament of a
lattice (:func:`twisted_onset`).

Heights ``z_m`` are the contract's (docs/raw-data.md): metres up from the
water plane. Angles in degrees, speeds in m/s.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no
  authors), "VPP-Driven Sail and Foil Trim Optimization for the Olympic NACRA 17
  Foiling Catamaran", c. 2024, eq. 14 (apparent wind from TWS(z), TWA, boat
  speed, leeway and heel) and sec. 4.5 (the tunnel's reference speed is at mast
  top).
* seed 001: Hamburg University of Technology, panMARE group, "AC75 Aerodynamic
  Performance Prediction via BEM", c. 2024, sec. 3 (a logarithmic AWS gradient
  with a reference height of 10 m).
* J. Counihan, "Adiabatic atmospheric boundary layers: a review and analysis
  of data from the period 1880-1972", Atmospheric Environment 9, 1975 (the
  power-law exponent over open water, about 0.1-0.14).
* F. Fossati, "Aero-Hydrodynamics and the Performance of Sailing Yachts",
  Adlard Coles Nautical, 2009, the chapter on the true wind gradient and the
  apparent wind twist it makes.
"""

from __future__ import annotations

import numpy as np

from .solver import OnsetFlow, OnsetError


def _heights(z_m, *, above_m: float = 0.0, at_allowed: bool = True) -> np.ndarray:
    """Finite heights at or above ``above_m`` (strictly above unless ``at_allowed``), else OnsetError."""
    z = np.asarray(z_m, dtype=float)
    ok = np.isfinite(z) & ((z >= above_m) if at_allowed else (z > above_m))
    if not np.all(ok):
        where = "the water plane (z >= 0 m)" if above_m == 0.0 else f"z0_m = {above_m:g} m"
        raise OnsetError(f"wind gradient: heights must lie above {where}, not {z[~ok].ravel()[0]:g} m")
    return z


def power_law_tws_mps(z_m, *, tws_ref_mps: float, z_ref_m: float, alpha: float) -> np.ndarray:
    """True wind speed (m/s) at height ``z_m`` by the power law of the surface layer.

    ``TWS(z) = TWS_ref (z / z_ref)**alpha`` (Counihan 1975; ``alpha`` about
    0.1-0.14 over open water). ``alpha = 0`` is a uniform wind, exactly.

    Parameters
    ----------
    z_m : array_like
        Heights above the water plane (m), >= 0 (the wind vanishes at the water).
    tws_ref_mps : float
        True wind speed at ``z_ref_m`` (m/s).
    z_ref_m : float
        Reference height (m), e.g. 10 m (the meteorological standard).
    alpha : float
        Exponent (dimensionless), >= 0.
    """
    if not (alpha >= 0.0 and z_ref_m > 0.0 and tws_ref_mps > 0.0):
        raise OnsetError(f"power-law wind gradient: needs alpha >= 0, z_ref_m > 0 and tws_ref_mps > 0, "
                         f"not alpha = {alpha:g}, z_ref_m = {z_ref_m:g}, tws_ref_mps = {tws_ref_mps:g}")
    return tws_ref_mps * (_heights(z_m) / z_ref_m) ** alpha


def log_law_tws_mps(z_m, *, tws_ref_mps: float, z_ref_m: float, z0_m: float) -> np.ndarray:
    """True wind speed (m/s) at height ``z_m`` by the logarithmic law of a neutral surface layer.

    ``TWS(z) = TWS_ref ln(z / z0) / ln(z_ref / z0)`` with ``z0_m`` the
    aerodynamic roughness length (about 2e-4 m over a moderate sea), the
    profile seed 001 uses (reference height 10 m). Heights must lie above
    ``z0_m``, where the law gives a positive speed.
    """
    if not (0.0 < z0_m < z_ref_m and tws_ref_mps > 0.0):
        raise OnsetError(f"log-law wind gradient: needs 0 < z0_m < z_ref_m and tws_ref_mps > 0, not "
                         f"z0_m = {z0_m:g}, z_ref_m = {z_ref_m:g}, tws_ref_mps = {tws_ref_mps:g}")
    z = _heights(z_m, above_m=z0_m, at_allowed=False)
    return tws_ref_mps * np.log(z / z0_m) / np.log(z_ref_m / z0_m)


def apparent_wind(tws_mps, *, twa_deg: float, boat_speed_mps: float, leeway_deg: float = 0.0,
                  heel_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Apparent wind angle (deg) and speed (m/s) from the true wind and the boat's motion (seed 000 eq. 14).

    In the boat's frame the wind the rig meets has the components (along the
    bow, across it)::

        a_x = TWS cos TWA + U cos LW
        a_y = TWS sin TWA cos(heel) + U sin LW

    ``AWS = |a|`` (eq. 14) and ``AWA = atan2(a_y, a_x)``. With ``TWS(z)``
    growing with height, AWA and AWS grow with height: the apparent-wind twist.

    Parameters
    ----------
    tws_mps : array_like
        True wind speed (m/s), e.g. :func:`power_law_tws_mps` at the heights.
    twa_deg : float
        True wind angle from the bow (deg).
    boat_speed_mps : float
        Boat speed through the water (m/s), >= 0.
    leeway_deg, heel_deg : float
        Leeway and heel angles (deg).
    """
    if not boat_speed_mps >= 0.0:
        raise OnsetError(f"apparent wind: the boat speed must be >= 0 m/s, not {boat_speed_mps:g}")
    tws = np.asarray(tws_mps, dtype=float)
    twa, lw, heel = np.radians(twa_deg), np.radians(leeway_deg), np.radians(heel_deg)
    a_x = tws * np.cos(twa) + boat_speed_mps * np.cos(lw)
    a_y = tws * np.sin(twa) * np.cos(heel) + boat_speed_mps * np.sin(lw)
    return np.degrees(np.arctan2(a_y, a_x)), np.hypot(a_x, a_y)


#: Wind-gradient laws by name: ``(function, its shape parameter)``. The campaign's
#: ``[sailplan.onset] profile`` key selects one.
PROFILES = {"power": (power_law_tws_mps, "alpha"), "log": (log_law_tws_mps, "z0_m")}


def true_wind_mps(z_m, *, profile: str, tws_ref_mps: float, z_ref_m: float, shape: float) -> np.ndarray:
    """``TWS(z)`` (m/s) by the law ``profile`` of :data:`PROFILES`, ``shape`` its ``alpha`` or ``z0_m``."""
    if profile not in PROFILES:
        raise OnsetError(f"wind gradient: profile must be one of {sorted(PROFILES)}, not {profile!r}")
    law, name = PROFILES[profile]
    return law(z_m, tws_ref_mps=tws_ref_mps, z_ref_m=z_ref_m, **{name: shape})


class _Profile:
    """``z -> awa`` or ``z -> aws`` of one twisted onset: a plain, picklable callable (no closure)."""

    def __init__(self, index: int, settings: dict):
        self.index, self.settings = index, dict(settings)

    def __call__(self, z_m):
        s = self.settings
        tws = true_wind_mps(z_m, profile=s["profile"], tws_ref_mps=s["tws_ref_mps"], z_ref_m=s["z_ref_m"],
                            shape=s["shape"])
        return apparent_wind(tws, twa_deg=s["twa_deg"], boat_speed_mps=s["boat_speed_mps"],
                             leeway_deg=s["leeway_deg"], heel_deg=s["heel_deg"])[self.index]


def twisted_onset(*, profile: str, tws_ref_mps: float, z_ref_m: float, shape: float, twa_deg: float,
                  boat_speed_mps: float, leeway_deg: float = 0.0, heel_deg: float = 0.0,
                  rho_kgm3: float = 1.25, coefficient_height_m: float | None = None) -> OnsetFlow:
    """The onset of a boat sailing in a wind gradient: AWA and AWS of every height (deg, m/s).

    The solver evaluates it at each collocation point (right-hand side), at
    each trailing-edge node (legs along the local onset with ``wake="onset"``)
    and at each bound filament (Kutta-Joukowski forces from the local onset).
    A trim (:meth:`OnsetFlow.rotated`) turns the whole profile: the sheet
    keeps its twist, as the sheeted-in rig of a boat sees it.

    Parameters
    ----------
    profile : {"power", "log"}
        Law of ``TWS(z)`` (:data:`PROFILES`).
    tws_ref_mps, z_ref_m : float
        True wind speed (m/s) at the reference height (m).
    shape : float
        ``alpha`` (power) or ``z0_m`` (log, m).
    twa_deg, boat_speed_mps, leeway_deg, heel_deg : float
        The sailing condition of :func:`apparent_wind`.
    rho_kgm3 : float
        Air density (kg/m^3).
    coefficient_height_m : float, optional
        Height whose AWA and AWS normalize the coefficients and define the
        lift and drag directions (``OnsetFlow.z_ref_m``); default the top of
        the lattice, where the tunnel measures (seed 000 sec. 4.5).
    """
    settings = {"profile": profile, "tws_ref_mps": float(tws_ref_mps), "z_ref_m": float(z_ref_m),
                "shape": float(shape), "twa_deg": float(twa_deg), "boat_speed_mps": float(boat_speed_mps),
                "leeway_deg": float(leeway_deg), "heel_deg": float(heel_deg)}
    _Profile(0, settings)(np.array([z_ref_m]))  # a bad setting fails here, in one line, not mid-solve
    return OnsetFlow(awa_deg=_Profile(0, settings), aws_mps=_Profile(1, settings), rho_kgm3=rho_kgm3,
                     z_ref_m=coefficient_height_m)


def linear_twist_onset(*, awa_deg: float, twist_deg_per_m: float, z0_m: float, aws_mps: float = 1.0,
                       rho_kgm3: float = 1.25) -> OnsetFlow:
    """An onset whose angle grows linearly with height, ``awa(z) = awa + twist_deg_per_m (z - z0_m)``, at one speed.

    The pure angular twist of the flow: the invariant of the tests (a sail in
    it carries the loading of the same sail twisted geometrically the other
    way in uniform onset) and the first-order part of any apparent-wind twist.
    """
    return OnsetFlow(awa_deg=_Linear(float(awa_deg), float(twist_deg_per_m), float(z0_m)),
                     aws_mps=float(aws_mps), rho_kgm3=rho_kgm3)


class _Linear:
    def __init__(self, awa_deg: float, rate_deg_per_m: float, z0_m: float):
        self.awa_deg, self.rate, self.z0_m = awa_deg, rate_deg_per_m, z0_m

    def __call__(self, z_m):
        return self.awa_deg + self.rate * (np.asarray(z_m, dtype=float) - self.z0_m)


def onset_twist_deg(flow: OnsetFlow, *, z_low_m: float, z_high_m: float) -> tuple[float, float]:
    """``(awa(z_high) - awa(z_low), aws(z_high) / aws(z_low))``: how much a profile twists and shears
    between two heights (deg, ratio)."""
    z = np.array([z_low_m, z_high_m], dtype=float)
    a, v = flow.awa_deg_at(z), flow.aws_mps_at(z)
    return float(a[1] - a[0]), float(v[1] / v[0])
