"""Physical models of the synthetic Nacra 17 demonstration campaign.

Every number in ``raw_data/nacra17-demo/`` comes from the small pure functions
of this module (and of :mod:`coefpack.synthetic.ac75` for the trim sweep),
evaluated by :mod:`coefpack.synthetic.write` with fixed seeds.  The models are
deliberately simple and stated here so that the tests can compare every fit
with a known truth.  Proportions follow seed 000 (Table 1, sec. 4.3, 6, 7, 8).

Conventions (those of ``docs/raw-data.md``):

* boat axes: x forward along the centreline, y to port, z up from the water
  plane; the wind comes from starboard, the sails are sheeted to port;
* onset flow for an apparent wind angle ``awa``: unit direction
  ``D = (-cos awa, sin awa, 0)`` (the drag axis); the lift axis is
  ``L = (sin awa, cos awa, 0)`` (to leeward and forward); the span axis of the
  sails is ``S = (0, 0, 1)`` (up, along the mast);
* the sail moments ``md, ml, ms`` are the components along ``D, L, S`` of the
  moment vector ``M = r x F`` about the balance origin (gooseneck projected to
  the water plane / tunnel floor).  A lift ``F_L`` acting at height ``z_ce``
  therefore gives ``M_D = + z_ce F_L`` (the contract's centre-of-effort
  definition) and a drag ``F_D`` gives ``M_L = - z_ce F_D``;
* coefficients: forces ``c = F / (q A_ref)``, moments
  ``m = M / (q A_ref**1.5)`` (seed 000 eq. 3-5), at model scale with
  ``A_ref_model = A_ref / model_scale**2``.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import math

import numpy as np

# --------------------------------------------------------------------------- #
# Boat, rig and environment (seed 000 Table 1, sec. 4.3, 8)
# --------------------------------------------------------------------------- #
SEED = 17_2024  #: root seed; each file draws from its own child stream

E_M = 2.5  #: main foot length
P_M = 8.7  #: main luff length
I_M = 6.6  #: deck to forestay hounds
J_M = 1.8  #: jib tack to mast
S_G_M = 9.86  #: geometric span: main headboard to water surface
RHO_AIR = 1.25
RHO_WATER = 1000.0
MODEL_SCALE = 5.6
LINEAR_AWA_DEG = (10.0, 25.0)
TWIST_RANGE_DEG = (0.0, 20.0)
MIRROR_Z_M = 0.0

LWL_M = 5.25  #: hull length (Table 1), used as waterline length
G = 9.81
NU_WATER = 1.19e-6  #: kinematic viscosity of water at 15 degC [m^2/s]
MASS_BOAT_KG = 134.0  #: light ship, class rules (sec. 8)
MASS_CREW_KG = 130.0  #: crew "in the same order of magnitude" (sec. 8)

DECK_Z_M = 0.55  #: deck height above the water plane (flying trim)
MAIN_FOOT_Z_M = S_G_M - P_M  #: boom height: headboard is S_G above the water
JIB_TACK_Z_M = 1.0  #: jib foot well above the deck (seed 000 sec. 2)

#: S_E / S_G of the upwind rig (seed 000 eq. 8)
SPAN_RATIO_TRUE = 0.719
#: S_E / S_G of the downwind rig with gennaker (not determinable from the data:
#: the downwind set has no points in the linear range)
SPAN_RATIO_DOWNWIND = 0.62


def reference_area(E=E_M, P=P_M, I=I_M, J=J_M) -> float:
    """Reference sail area ``A_ref = 0.5 (E P + I J)`` (seed 000 eq. 5)."""
    return 0.5 * (E * P + I * J)


A_REF_M2 = reference_area()
S_E_TRUE_M = SPAN_RATIO_TRUE * S_G_M


def efficiency_coefficient(a_ref: float, s_e: float) -> float:
    """Induced-drag efficiency ``CE = A_ref / (pi S_E^2)`` (seed 000 eq. 7)."""
    return a_ref / (math.pi * s_e**2)


def effective_span(a_ref: float, ce: float) -> float:
    """Effective span ``S_E = sqrt(A_ref / (pi dcD/dcL^2))`` (seed 000 eq. 6)."""
    return math.sqrt(a_ref / (math.pi * ce))


CE_TRUE = efficiency_coefficient(A_REF_M2, S_E_TRUE_M)
CE_DOWNWIND = efficiency_coefficient(A_REF_M2, SPAN_RATIO_DOWNWIND * S_G_M)


def _softplus(x):
    return np.logaddexp(0.0, x)


# --------------------------------------------------------------------------- #
# Sails: upwind set (main + jib)
# --------------------------------------------------------------------------- #
UPWIND = {
    "cl_slope_per_deg": 0.06,  # dcL/dAWA in the linear range
    "awa_zero_lift_deg": 2.5,
    "awa_stall_deg": 26.0,  # end of the linear range (just above 25 deg)
    "stall_tau_deg": 5.0,
    "stall_decay_per_deg": 0.012,
    "cd0": 0.075,  # zero-lift drag: rig, platform, crew dummies
    "cd0_form_amp": 0.003,  # model-form error: parabola in AWA, not in cL^2
    "cd_sep_per_deg2": 0.0009,  # separation drag beyond the stall angle
    "cd_sep_width_deg": 2.0,
    "cs0": 0.004,  # spanwise force ~ two orders below lift
    "cs_per_cl": 0.007,
    "vce_at_20deg": 0.435,  # z_ce / S_G
    "vce_per_deg": -0.0008,
    "x_ce_m": -0.95,  # centre of effort aft of the gooseneck (full scale)
}


def upwind_cl(awa_deg, p=UPWIND):
    """Upwind lift coefficient.

    Linear ``cl = a (awa - awa0)`` up to the stall angle ``awa_s`` (26 deg, so
    the whole contract range 10-25 deg is exactly linear); beyond it a C1
    continuation ``cl_s + a tau (1 - e^(-x/tau)) - m (x - tau (1 - e^(-x/tau)))``
    with ``x = awa - awa_s`` that peaks near 35 deg and then falls off slowly.
    """
    awa = np.asarray(awa_deg, dtype=float)
    a, a0, a_s = p["cl_slope_per_deg"], p["awa_zero_lift_deg"], p["awa_stall_deg"]
    tau, m = p["stall_tau_deg"], p["stall_decay_per_deg"]
    lin = a * (awa - a0)
    x = np.maximum(awa - a_s, 0.0)
    sat = tau * (1.0 - np.exp(-x / tau))
    post = a * (a_s - a0) + a * sat - m * (x - sat)
    return np.where(awa <= a_s, lin, post)


def upwind_cd0(awa_deg, p=UPWIND):
    """Zero-lift drag ``cd0(awa)``: constant plus a small parabola in AWA
    (model-form error the ``cd = cd0 + CE cl^2`` fit cannot represent, biasing
    CE by only ~0.2 %) plus separation drag that only grows beyond the stall
    angle: ``k w^2 softplus((awa - awa_s)/w)^2``."""
    awa = np.asarray(awa_deg, dtype=float)
    lo, hi = LINEAR_AWA_DEG
    u = (awa - 0.5 * (lo + hi)) / (0.5 * (hi - lo))
    w = p["cd_sep_width_deg"]
    sep = p["cd_sep_per_deg2"] * (w * _softplus((awa - p["awa_stall_deg"]) / w)) ** 2
    return p["cd0"] + p["cd0_form_amp"] * u**2 + sep


def upwind_cd(awa_deg, cl=None, p=UPWIND):
    """``cd = cd0(awa) + CE_true cl^2`` (seed 000 eq. 1 with eq. 7's CE); ``cl``
    defaults to the optimally trimmed ``upwind_cl(awa)``."""
    if cl is None:
        cl = upwind_cl(awa_deg, p)
    return upwind_cd0(awa_deg, p) + CE_TRUE * np.asarray(cl) ** 2


def upwind_cs(cl, p=UPWIND):
    """Spanwise force coefficient: ``cs0 + k cl`` (about 1 % of the lift)."""
    return p["cs0"] + p["cs_per_cl"] * np.asarray(cl)


def upwind_vce(awa_deg, p=UPWIND):
    """Vertical centre of effort ``z_ce / S_G`` (about 0.43, falling slightly
    with AWA as the trimmer twists the main off)."""
    return p["vce_at_20deg"] + p["vce_per_deg"] * (np.asarray(awa_deg, dtype=float) - 20.0)


# --------------------------------------------------------------------------- #
# Sails: downwind set (main + jib + gennaker), AWA 40-150 deg
# --------------------------------------------------------------------------- #
DOWNWIND = {
    "cl_max": 2.25,  # normalized by the same A_ref: the gennaker adds area
    "awa_cl_max_deg": 78.0,
    "cl_width_deg": 58.0,
    "cd0": 0.11,
    "cd_sep": 1.55,  # separated (drag-dominated) flow at deep angles
    "awa_sep_deg": 105.0,
    "sep_width_deg": 16.0,
    "cs0": 0.006,
    "cs_per_cl": 0.006,
    "vce": 0.38,  # the gennaker lowers the centre of effort
    "vce_per_deg": -0.0002,
    "x_ce_m": 0.25,  # gennaker pulls the centre of effort forward
}


def downwind_cl(awa_deg, p=DOWNWIND):
    """Downwind lift: Gaussian bump ``cl_max exp(-((awa - awa_max)/w)^2)``."""
    awa = np.asarray(awa_deg, dtype=float)
    return p["cl_max"] * np.exp(-(((awa - p["awa_cl_max_deg"]) / p["cl_width_deg"]) ** 2))


def downwind_cd(awa_deg, cl=None, p=DOWNWIND):
    """Downwind drag: ``cd0 + CE_dw cl^2 + cd_sep / (1 + exp(-(awa - awa_sep)/w))``."""
    awa = np.asarray(awa_deg, dtype=float)
    if cl is None:
        cl = downwind_cl(awa, p)
    sep = p["cd_sep"] / (1.0 + np.exp(-(awa - p["awa_sep_deg"]) / p["sep_width_deg"]))
    return p["cd0"] + CE_DOWNWIND * np.asarray(cl) ** 2 + sep


def downwind_cs(cl, p=DOWNWIND):
    return p["cs0"] + p["cs_per_cl"] * np.asarray(cl)


def downwind_vce(awa_deg, p=DOWNWIND):
    return p["vce"] + p["vce_per_deg"] * (np.asarray(awa_deg, dtype=float) - 90.0)


def dls_axes(awa_deg):
    """Unit D, L, S axes in boat coordinates, arrays of shape (n, 3)."""
    a = np.radians(np.asarray(awa_deg, dtype=float))
    z = np.zeros_like(a)
    d = np.stack([-np.cos(a), np.sin(a), z], axis=-1)
    l_ = np.stack([np.sin(a), np.cos(a), z], axis=-1)
    s = np.stack([z, z, z + 1.0], axis=-1)
    return d, l_, s


def sail_moment_coefficients(awa_deg, cd, cl, cs, z_ce_m, x_ce_m, a_ref=A_REF_M2):
    """Moment coefficients ``(md, ml, ms)`` of forces ``(cd, cl, cs)`` acting at
    ``r = (x_ce, 0, z_ce)`` (full scale, boat axes): ``m = (r / sqrt(A_ref)) x c``
    projected on D, L, S.  Gives ``md = cl z_ce/sqrt(A) - cs x_ce sin(awa)/sqrt(A)``."""
    d, l_, s = dls_axes(awa_deg)
    cd, cl, cs = (np.asarray(v, dtype=float)[..., None] for v in (cd, cl, cs))
    c = cd * d + cl * l_ + cs * s
    z_ce = np.asarray(z_ce_m, dtype=float) * np.ones(c.shape[:-1])
    x_ce = np.asarray(x_ce_m, dtype=float) * np.ones(c.shape[:-1])
    r = np.stack([x_ce, np.zeros_like(z_ce), z_ce], axis=-1) / math.sqrt(a_ref)
    m = np.cross(r, c)
    return (m * d).sum(-1), (m * l_).sum(-1), (m * s).sum(-1)


# --------------------------------------------------------------------------- #
# Foils: force areas, seed 000 eq. 17-20
# --------------------------------------------------------------------------- #
#: Coefficients of eq. 18-20 in the foil's DLS axes.  For the semi-L
#: daggerboard and the T-rudder L is the horizontal side force (mostly
#: leeway), S the spanwise force = vertical lift of the tip / T-bar (mostly
#: pitch).  Areas in m^2, derivatives per degree, fly in mm.
DAGGERBOARD = {
    "AL0": 0.002, "dAL_dLW": 0.014, "dAL_dpitch": -0.0008, "l_f": 0.6, "l_u": 0.05,
    "AS0": 0.028, "dAS_dLW": 0.005, "dAS_dpitch": 0.014, "s_f": 0.25, "s_u": -0.03,
    "AD0": 0.0028, "dAD_dLW": 5e-5, "dAD_dpitch": 1.5e-4,
    "d2AD_dLW2": 8e-5, "d2AD_dpitch2": 1e-4, "d2AD_dLWdpitch": 2e-5,
    "d_f": 0.55, "d_u": -0.12,
}
RUDDER = {
    "AL0": 0.001, "dAL_dLW": 0.006, "dAL_dpitch": 0.0, "l_f": 0.7, "l_u": 0.04,
    "AS0": 0.005, "dAS_dLW": 0.0003, "dAS_dpitch": 0.0075, "s_f": 0.15, "s_u": -0.02,
    "AD0": 0.0014, "dAD_dLW": 2e-5, "dAD_dpitch": 6e-5,
    "d2AD_dLW2": 4e-5, "d2AD_dpitch2": 5e-5, "d2AD_dLWdpitch": 1e-5,
    "d_f": 0.5, "d_u": -0.12,
}
#: Model-form terms outside eq. 18-20 (no fit of eq. 18-20 can be exact):
#: a bilinear LW*pitch term in AL, an onset of tip stall -k pitch^2 in AS, a
#: spray term in AD growing with fly^2, and the heel coupling of the semi-L
#: (leeward heel turns part of the side force into vertical lift, sec. 9.3).
DAGGERBOARD_FORM = {"AL_lw_pitch": 1e-4, "AS_pitch2": -2e-4, "AD_fly2": 2e-4, "heel_coupling": 1.0}
RUDDER_FORM = {"AL_lw_pitch": 5e-5, "AS_pitch2": -1e-4, "AD_fly2": 1e-4, "heel_coupling": 0.5}

FOIL_PARAMS = {"daggerboard": DAGGERBOARD, "rudder": RUDDER}
#: Planform areas the coefficients are sized for (not used by eq. 18-20):
#: daggerboard AD0 / A = 0.0127 and rudder 0.0117 are plausible profile drag
#: coefficients; dAS/dpitch = 0.014 m^2/deg lets the leeward board and rudder
#: lift the 264 kg boat at about 5.7 m/s (``takeoff_speed``).
PLANFORM_AREA_M2 = {"daggerboard": 0.22, "rudder": 0.12}
FOIL_FORM = {"daggerboard": DAGGERBOARD_FORM, "rudder": RUDDER_FORM}


def foil_force_areas_eq(p, u_mps, leeway_deg, pitch_deg, fly_mm):
    """Force areas ``(AL, AD, AS)`` [m^2] exactly as seed 000 eq. 18-20."""
    u = np.asarray(u_mps, dtype=float) / 10.0
    lw = np.asarray(leeway_deg, dtype=float)
    pt = np.asarray(pitch_deg, dtype=float)
    fl = np.asarray(fly_mm, dtype=float) / 1000.0
    al = (p["AL0"] + p["dAL_dLW"] * lw + p["dAL_dpitch"] * pt) * (1 - p["l_f"] * fl) * u ** p["l_u"]
    as_ = (p["AS0"] + p["dAS_dLW"] * lw + p["dAS_dpitch"] * pt) * (1 - p["s_f"] * fl) * u ** p["s_u"]
    ad = (
        p["AD0"] + p["dAD_dLW"] * lw + p["dAD_dpitch"] * pt
        + p["d2AD_dLW2"] * lw**2 + p["d2AD_dpitch2"] * pt**2 + p["d2AD_dLWdpitch"] * lw * pt
    ) * (1 - p["d_f"] * fl) * u ** p["d_u"]
    return al, ad, as_


def foil_force_areas_true(p, form, u_mps, leeway_deg, pitch_deg, fly_mm, heel_deg=0.0):
    """The "CFD" truth: eq. 18-20 plus the model-form terms of ``form``.

    ``AL += k_lp LW pitch``, ``AS += k_pp pitch^2``, ``AD += k_f (fly/1000)^2``
    (areas in m^2, angles in deg), then the heel coupling rotates the pair
    (AL, AS) by ``c_h * heel``: ``AS' = AS + c_h AL sin(heel)``,
    ``AL' = AL - c_h AS sin(heel)``.
    """
    al, ad, as_ = foil_force_areas_eq(p, u_mps, leeway_deg, pitch_deg, fly_mm)
    lw = np.asarray(leeway_deg, dtype=float)
    pt = np.asarray(pitch_deg, dtype=float)
    fl = np.asarray(fly_mm, dtype=float) / 1000.0
    al = al + form["AL_lw_pitch"] * lw * pt
    as_ = as_ + form["AS_pitch2"] * pt**2
    ad = ad + form["AD_fly2"] * fl**2
    sh = form["heel_coupling"] * np.sin(np.radians(np.asarray(heel_deg, dtype=float)))
    return al - sh * as_, ad, as_ + sh * al


def takeoff_speed(dagger_pitch_deg=6.0, rudder_pitch_deg=4.0, leeway_deg=2.0, fly_mm=0.0,
                  mass_kg=MASS_BOAT_KG + MASS_CREW_KG):
    """Boat speed at which the leeward daggerboard and the leeward rudder carry
    the whole weight (hulls just touching, ``fly = 0``), from the eq. 19 truth.
    Solved by bisection on ``0.5 rho u^2 (AS_db + AS_r) = m g``."""
    def lift(u):
        _, _, s_db = foil_force_areas_eq(DAGGERBOARD, u, leeway_deg, dagger_pitch_deg, fly_mm)
        _, _, s_r = foil_force_areas_eq(RUDDER, u, leeway_deg, rudder_pitch_deg, fly_mm)
        return 0.5 * RHO_WATER * u * u * float(s_db + s_r) - mass_kg * G

    lo, hi = 0.5, 20.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if lift(mid) > 0:
            hi = mid
        else:
            lo = mid
    return 0.5 * (lo + hi)


# --------------------------------------------------------------------------- #
# Hull: one hull, seed 000 sec. 7
# --------------------------------------------------------------------------- #
HULL = {
    "lwl_m": LWL_M,
    "wetted_area_coeff": 2.62,  # S = c sqrt(V L)
    "form_factor": 1.12,  # 1 + k
    "fn_hump": 0.5,  # Froude number of the wave-resistance peak
    "rw_over_w_peak": 0.02,  # Rw / (rho g V) at the hump for V = V_ref
    "v_ref_m3": 0.34,
    "spray_area_m2": 4e-4,  # model-form term: 0.5 rho u^2 A_spray sqrt(V/V_ref)
}


def hull_wetted_area(v_m3, p=HULL):
    """Wetted surface of a slender hull ``S = c sqrt(V L)`` [m^2]."""
    return p["wetted_area_coeff"] * np.sqrt(np.asarray(v_m3, dtype=float) * p["lwl_m"])


def ittc57_cf(re):
    """ITTC-1957 friction line ``Cf = 0.075 / (log10 Re - 2)^2``."""
    return 0.075 / (np.log10(re) - 2.0) ** 2


def wave_shape(fn, p=HULL):
    """``x^4 / (1 + x^6)`` with ``x = Fn / Fn0``: rises like Fn^4, decays like
    Fn^-2 at high speed; peaks at ``x = 2^(1/6)``, i.e. at ``Fn = fn_hump``."""
    fn0 = p["fn_hump"] / 2.0 ** (1.0 / 6.0)
    x = np.asarray(fn, dtype=float) / fn0
    return x**4 / (1.0 + x**6)


WAVE_SHAPE_PEAK = 2.0 ** (4.0 / 6.0) / 3.0  # value of x^4/(1+x^6) at its maximum


def hull_resistance_parts(u_mps, v_m3, p=HULL):
    """``(R_friction, R_wave, R_spray)`` [N] of one hull.

    * friction: ``(1+k) 0.5 rho u^2 S Cf_ITTC57(u L / nu)``;
    * wave: ``rho g V * (Rw/W)_peak (V/V_ref)^(1/3) wave_shape(Fn) / peak``,
      ``Fn = u / sqrt(g L)`` on the 5.25 m waterline (hump at Fn 0.5, 3.59 m/s);
    * spray (model-form error): ``0.5 rho u^2 A_spray sqrt(V/V_ref)``.
    """
    u = np.asarray(u_mps, dtype=float)
    v = np.asarray(v_m3, dtype=float)
    L = p["lwl_m"]
    q = 0.5 * RHO_WATER * u**2
    rf = p["form_factor"] * q * hull_wetted_area(v, p) * ittc57_cf(u * L / NU_WATER)
    fn = u / np.sqrt(G * L)
    rw = (RHO_WATER * G * v * p["rw_over_w_peak"] * (v / p["v_ref_m3"]) ** (1.0 / 3.0)
          * wave_shape(fn, p) / WAVE_SHAPE_PEAK)
    rs = q * p["spray_area_m2"] * np.sqrt(v / p["v_ref_m3"])
    return rf, rw, rs


def hull_resistance(u_mps, v_m3, p=HULL):
    """Total true resistance ``R_f + R_w + R_spray`` [N]."""
    rf, rw, rs = hull_resistance_parts(u_mps, v_m3, p)
    return rf + rw + rs


def hull_sinkage_trim(u_mps, v_m3, p=HULL):
    """Optional columns: sinkage [m] (squat near the hump, rise beyond) and
    trim [deg] (bow up through the hump), smooth illustrative models."""
    u = np.asarray(u_mps, dtype=float)
    v = np.asarray(v_m3, dtype=float)
    fn = u / np.sqrt(G * p["lwl_m"])
    shape = wave_shape(fn, p) / WAVE_SHAPE_PEAK
    sink = -0.03 * (v / p["v_ref_m3"]) ** 0.5 * shape + 0.004 * fn**2
    trim = 1.2 * (v / p["v_ref_m3"]) ** 0.5 * shape
    return sink, trim


# --------------------------------------------------------------------------- #
# Sail plan geometry
# --------------------------------------------------------------------------- #
SAILPLAN = {
    "main": {
        "eta": [0.0, 0.15, 0.3, 0.45, 0.6, 0.75, 0.9, 1.0],
        "z_foot_m": MAIN_FOOT_Z_M, "z_head_m": S_G_M,
        "chord_foot_m": E_M, "chord_head_m": 0.9, "roach_m": 0.1,  # big headboard
        "sheet_foot_deg": 1.0, "twist_deg": 10.0,  # linear twist foot -> head
        "camber_foot": 0.10, "camber_head": 0.06,
    },
    "jib": {
        "eta": [0.0, 0.25, 0.5, 0.75, 1.0],
        "z_foot_m": JIB_TACK_Z_M, "z_head_m": 6.1,
        "chord_foot_m": 1.5, "chord_head_m": 0.2, "roach_m": 0.0,
        "sheet_foot_deg": 9.0, "twist_deg": 8.0,
        "camber_foot": 0.07, "camber_head": 0.05,
    },
}
HOUNDS_Z_M = DECK_Z_M + I_M  #: forestay hounds on the mast


def forestay_x(z_m):
    """x of the forestay (from the jib tack fitting at (J, deck) to the hounds on
    the mast at (0, deck + I)) at height z: the jib luff lies on it."""
    return J_M * (HOUNDS_Z_M - np.asarray(z_m, dtype=float)) / I_M


def sail_sections(surface: str):
    """Sections of one sail, foot to head: dict of arrays ``x_le, y_le, z_le,
    x_te, y_te, z_te, camber, chord, sheet_deg``.

    The main luff is the mast (x = 0, y = 0); the jib luff lies on the forestay.
    Each section's chord is sheeted to port by ``sheet_foot + twist * eta``
    (linear twist), so its incidence at a given AWA is ``awa - sheet``.
    Chord ``c_foot (1 - eta) + c_head eta + roach sin(pi eta)``.
    """
    s = SAILPLAN[surface]
    eta = np.asarray(s["eta"], dtype=float)
    z = s["z_foot_m"] + eta * (s["z_head_m"] - s["z_foot_m"])
    chord = s["chord_foot_m"] * (1 - eta) + s["chord_head_m"] * eta + s["roach_m"] * np.sin(np.pi * eta)
    sheet = s["sheet_foot_deg"] + s["twist_deg"] * eta
    x_le = np.zeros_like(z) if surface == "main" else forestay_x(z)
    y_le = np.zeros_like(z)
    d = np.radians(sheet)
    x_te = x_le - chord * np.cos(d)
    y_te = y_le + chord * np.sin(d)
    camber = s["camber_foot"] + (s["camber_head"] - s["camber_foot"]) * eta
    return {"x_le": x_le, "y_le": y_le, "z_le": z, "x_te": x_te, "y_te": y_te, "z_te": z.copy(),
            "camber": camber, "chord": chord, "sheet_deg": sheet}


def sail_area(surface: str) -> float:
    """Area of a sail from its sections (trapezoidal rule over height)."""
    sec = sail_sections(surface)
    return float(np.trapezoid(sec["chord"], sec["z_le"]))


def camber_surface(sec, n_chord: int = 10):
    """Points of the cambered sail surface, shape (n_sections, n_chord+1, 3):
    parabolic camber line ``4 f s (1 - s) c`` offset to leeward, normal to the
    chord in the horizontal plane."""
    s = np.linspace(0.0, 1.0, n_chord + 1)
    le = np.stack([sec["x_le"], sec["y_le"], sec["z_le"]], axis=-1)
    te = np.stack([sec["x_te"], sec["y_te"], sec["z_te"]], axis=-1)
    d = np.radians(sec["sheet_deg"])
    normal = np.stack([np.sin(d), np.cos(d), np.zeros_like(d)], axis=-1)  # to leeward (+y)
    offset = 4.0 * sec["camber"][:, None] * s[None, :] * (1 - s[None, :]) * sec["chord"][:, None]
    return le[:, None, :] + s[None, :, None] * (te - le)[:, None, :] + offset[..., None] * normal[:, None, :]
