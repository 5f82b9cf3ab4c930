"""Forces, moments and equilibrium residuals of the sailing catamaran (seed 000 sec. 3-8).

Everything is vectorized over ``n`` states (rows), and written once for plain
arrays and for :class:`~coefpack.vpp.jets.Jet` states (:func:`seeded`): then
every output carries its exact partial derivatives with respect to the state,
through the models' analytic gradients (issue 19 item 6).

Frames (seed 000 sec. 3; the raw-data contract's axes, x forward, y to port, z up):

* **body** ``x'y'z'``: fixed to the platform, ``x'`` along the centreline,
  ``z'`` along the mast; origin ``O`` on the centreline at keel-line height;
* **heading** ``H``: the body frame without heel (horizontal, x along the
  heading);
* **equilibrium** ``XYZ``: ``X`` along the boat's velocity through the water
  (the course), ``Z`` up, ``Y`` horizontal. The heading lies ``LW`` to
  windward of ``X``.

``side = +1`` when the wind comes from starboard (leeward is +y), ``-1`` from
port. Heel ``phi`` is positive to leeward. With ``s = side``::

    R = Rz(-s LW) Rx(-s phi)      body -> equilibrium

so the mast ``z'`` is ``(.., s sin phi, cos phi)`` (tipped to leeward) and the
heading ``x'`` is ``(cos LW, -s sin LW, 0)`` (to windward of the course).

Wind. True wind speed at height ``z`` follows a logarithmic profile
``TWS(z) = TWS_ref ln(z/z0) / ln(z_ref/z0)``; the sail coefficients take the
apparent wind at the mast top (``sail_height_m``, default ``S_G``: the tunnel
measured its reference speed there, sec. 4.5). ``TWA`` is the angle between
the true wind and the heading (as in eq. 14 and 25); the course is
``TWA + LW`` off the wind, ``VMG = U cos(TWA + LW)``. The apparent wind is the
vector ``w - U X``, resolved in the body frame; AWA and AWS are taken in the
plane normal to the mast (eq. 14: the cross component is scaled by ``cos phi``).
Eq. 14 as printed adds ``U sin LW`` to the cross wind; with leeway to
leeward the boat's sideways motion *reduces* the cross component, so the
vector form (minus) is used here -- the printed sign reads as an OCR or
sign-convention artefact.

Forces (all about ``O``):

* sails: the :class:`~coefpack.vpp.models.SailModel` wrench (starboard
  tack), mirrored for port tack, moved from the rig origin to ``O`` and
  rotated to ``XYZ``; twist acts only where the sail model's
  ``applied_twist`` says its rates hold, elsewhere it is held at 0;
* foils: leeward and windward daggerboard, leeward and windward rudder, each
  at its own pitch and its own fly height ``fly + z(R r_origin)`` (heel lifts
  the windward foils). The rudders see ``LW + RA``. DLS axes of a foil: D
  along the water flow (-X), S the root span direction (the mast direction
  ``z'``) made normal to D, L = normal to both, pointing to windward. Forces
  act at the foil's ``force_point_m``;
* hulls: each of the two hulls (at ``y = +-hull_y_m``) carries the buoyancy
  ``V(d) = V_ref (d/d_ref)^n`` of the immersion ``d`` of its own bottom below
  the water plane and has the resistance ``R(U, V)`` along -X. ``V = 0`` for
  both: the boat flies;
* gravity: ``m g`` down at ``cg_z_m`` above ``O``: the light ship on the
  centreline at ``light_ship_x_m``, the crew at ``(crew_x_m, crew_y_m)``,
  ``crew_y_m`` positive to windward.

Equilibrium (eq. 22 and the roll balance): ``sum Fx = sum Fy = sum Fz + m g
= sum Mx = sum My = sum Mz = 0`` with moments about ``O`` in the heading
frame (``res_mx_nm``, ``res_my_nm``, ``res_mz_nm``); the solver imposes
``Mz`` only with ``yaw_balance`` (seed 000's variant leaves it to mast rake,
sec. 8). Eq. 23's inequality becomes the crew's bounds: the crew balances
roll from the leeward hull to full trapeze. ``heeling_moment_nm`` (flow
forces of sails and foils about ``x'``) and ``righting_moment_max_nm`` (crew
at full trapeze, :func:`righting_moment_max`) are reported.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from . import jets as J
from .boat import STATE_NAMES, Boat
from .models import Models

FOILS = (  # (key, role, which side, pitch variable, adds rudder angle)
    ("board_lee", "daggerboard", +1, "pitch_board_lee_deg", False),
    ("board_wind", "daggerboard", -1, "pitch_board_wind_deg", False),
    ("rudder_lee", "rudder", +1, "pitch_rudder_lee_deg", True),
    ("rudder_wind", "rudder", -1, "pitch_rudder_wind_deg", True),
)


def wind_profile_factor(boat: Boat, height_m: float) -> float:
    """``TWS(height) / TWS(reference height)`` of the logarithmic profile."""
    z0 = boat.roughness_length_m
    return math.log(height_m / z0) / math.log(boat.wind_reference_height_m / z0)


def sail_height(boat: Boat, models: Models, sail_set: str) -> float:
    if boat.sail_height_m is not None:
        return boat.sail_height_m
    s = models.sail(sail_set)
    return float(getattr(s, "s_g", None) or boat.geometric_span_m or 10.0)


def rotations(side: int, heel_deg, leeway_deg):
    """``(R, Hm)``: body -> equilibrium and heading -> equilibrium rotations, ``(n, 3, 3)``."""
    s = float(side)
    phi, lw = J.radians(heel_deg), J.radians(leeway_deg)
    cp, sp, cl, sl = J.cos(phi), J.sin(phi), J.cos(lw), J.sin(lw)
    rx = _matrix({(0, 0): 1.0, (1, 1): cp, (1, 2): s * sp, (2, 1): -s * sp, (2, 2): cp})
    hm = _matrix({(0, 0): cl, (0, 1): s * sl, (1, 0): -s * sl, (1, 1): cl, (2, 2): 1.0})
    return J.matmul(hm, rx), hm


def _matrix(entries):
    """``(n, 3, 3)`` rows from their non-zero entries ``{(i, j): (n,) array, Jet or number}``.

    Filled in place rather than stacked (eight np.stack calls cost more than the trigonometry
    at the solver's ~14 rows); the same entries, so the same rotations bit for bit.
    """
    n = max(np.size(J.value(e)) for e in entries.values())
    m = np.zeros((n, 3, 3))
    for (i, j), e in entries.items():
        m[:, i, j] = J.value(e)
    jets = [e for e in entries.values() if J.is_jet(e)]
    if not jets:
        return m
    d = np.zeros((n, 3, 3, jets[0].d.shape[-1]))
    for (i, j), e in entries.items():
        if J.is_jet(e):
            d[:, i, j] = e.d
    return J.Jet(m, d)


def righting_moment_max(boat: Boat, heel_deg) -> np.ndarray:
    """Righting moment of crew and platform weight about ``x'`` with the crew at full trapeze, N m.

    ``g (m_crew y_max cos phi - m z_cg sin phi)`` with ``y_max`` the upper bound of
    ``crew_y_m`` (seed 000 sec. 8). Reported for the trim plot; the roll balance
    itself is the equality ``res_mx_nm = 0`` with the crew inside its bounds.
    """
    phi = J.radians(heel_deg)
    g = boat.g_mps2
    return g * (boat.crew_kg * boat.crew_arm_m * J.cos(phi) - boat.mass_kg * boat.cg_z_m * J.sin(phi))


def hull_buoyancy(boat: Boat, immersion_m) -> np.ndarray:
    """Displaced volume of one hull at an immersion of its bottom, m^3."""
    d = J.maximum(immersion_m if J.is_jet(immersion_m) else np.asarray(immersion_m, float), 0.0)
    return boat.hull_reference_volume_m3 * (d / boat.hull_reference_draft_m) ** boat.hull_draft_exponent


def evaluate(models: Models, boat: Boat, sail_set, tws_mps, side: int,
             x: Mapping[str, np.ndarray], *, extrapolate: bool = True) -> dict:
    """Forces, moments, residuals and derived quantities at ``n`` states.

    Parameters
    ----------
    sail_set : str or sequence of str
        The sail set of every row, or one per row.
    tws_mps : float or array_like
        True wind speed at the reference height, m/s: one for every row or one per row.
    x : mapping
        Every name of :data:`coefpack.vpp.boat.VARIABLES` and ``twa_deg``
        (the magnitude; ``side`` gives the tack), arrays broadcastable to ``(n,)``;
        or the Jets of :func:`seeded` (every output then a Jet: its value, bit
        for bit the plain one, and its exact partial derivatives with respect to
        the state; the models must take Jets, :attr:`coefpack.vpp.models.Models.tangents`).
    extrapolate : bool
        Passed to every model; ``False`` raises ``OutOfRangeError`` outside
        a validity range.

    Returns
    -------
    dict of ``(n,)`` arrays. Residuals ``res_fx_n, res_fy_n, res_fz_n``
    (N, in XYZ, ``res_fz_n`` includes ``-m g``), ``res_mx_nm``, ``res_my_nm``,
    ``res_mz_nm`` (N m, heading axes, ``My`` positive bow down), the twist that
    acts ``twist_applied_deg``, per-hull buoyancy, ``heeling_moment_nm`` and
    ``righting_moment_max_nm``; apparent wind, foil fly heights, buoyancy and
    force components for reporting.
    """
    s = 1 if side >= 0 else -1
    if J.is_jet(x[STATE_NAMES[0]]):
        v = {k: x[k] for k in STATE_NAMES}
    else:
        v = dict(zip(STATE_NAMES, np.broadcast_arrays(*(np.asarray(x[k], float).ravel() for k in STATE_NAMES))))
    n = v[STATE_NAMES[0]].size
    R, hm = rotations(s, v["heel_deg"], v["leeway_deg"])
    groups = _sail_groups(sail_set)
    out = _apparent_wind(models, boat, groups, tws_mps, s, v, R)
    f_sail, m_total = _sails_of(models, groups, boat, s, v, R, out, extrapolate)
    f_total = f_sail.copy()
    _foils(models, boat, s, v, R, f_total, m_total, out, extrapolate)
    heeling = -s * J.dot(m_total, R[:, :, 0])   # flow forces of sails and foils about x'
    _hulls(models, boat, s, v, R, f_total, m_total, out, extrapolate)
    # Gravity: the light ship on the centreline, the crew at (crew_x, crew_y to windward).
    for mass, x_m, y_m in ((boat.light_ship_kg, np.full(n, boat.light_ship_x_m), np.zeros(n)),
                           (boat.crew_kg, v["crew_x_m"], -s * v["crew_y_m"])):
        p_g = J.matvec(R, J.stack([x_m, y_m, np.full(n, boat.cg_z_m)], -1))
        w = np.zeros((n, 3))
        w[:, 2] = -mass * boat.g_mps2
        f_total += w
        m_total += J.cross(p_g, w)
    m_head = J.matvec_t(hm, m_total)
    out.update({
        "res_fx_n": f_total[:, 0], "res_fy_n": f_total[:, 1], "res_fz_n": f_total[:, 2],
        "res_mx_nm": m_head[:, 0], "res_my_nm": m_head[:, 1], "res_mz_nm": m_head[:, 2],
        "heeling_moment_nm": heeling, "righting_moment_max_nm": righting_moment_max(boat, v["heel_deg"]),
        "buoyancy_m3": out["buoyancy_lee_m3"] + out["buoyancy_wind_m3"],
        "hull_resistance_n": out["hull_resistance_lee_n"] + out["hull_resistance_wind_n"],
        "sail_drive_n": f_sail[:, 0], "sail_side_n": s * f_sail[:, 1], "sail_vertical_n": f_sail[:, 2],
    })
    return out


def seeded(x: Mapping[str, np.ndarray]) -> dict:
    """The states ``x`` (every name of ``STATE_NAMES``) as Jets: ``d[:, i]`` is 1 for ``STATE_NAMES[i]``.

    :func:`evaluate` of them gives every output's partial derivatives with respect to
    the state variables, in their units (per m/s, per deg, ...).
    """
    arrays = np.broadcast_arrays(*(np.asarray(x[k], float).ravel() for k in STATE_NAMES))
    return dict(zip(STATE_NAMES, J.seeds(arrays)))


def _sail_groups(sail_set) -> list:
    """``[(name, rows)]``: one sail set for every row (a name) or one per row (vpp/lockstep.py stacks
    conditions of several sail sets and wind speeds into one call)."""
    if isinstance(sail_set, str):
        return [(sail_set, slice(None))]
    names = np.asarray(sail_set)
    return [(name, np.flatnonzero(names == name)) for name in dict.fromkeys(sail_set)]


def _apparent_wind(models, boat, groups, tws_mps, s, v, R) -> dict:
    """AWA, AWS (eq. 14, vector form, in the plane normal to the mast) and the VMG of the states."""
    n, u = v["u_mps"].size, v["u_mps"]
    factor = np.empty(n)
    for name, rows in groups:
        factor[rows] = wind_profile_factor(boat, sail_height(boat, models, name))
    tws_top = np.broadcast_to(np.asarray(tws_mps, float) * factor, (n,))
    beta = J.radians(v["twa_deg"] + v["leeway_deg"])          # course angle off the wind
    air = -tws_top[:, None] * J.stack([J.cos(beta), -s * J.sin(beta), np.zeros(n)], -1)
    app_e = air - J.stack([u, np.zeros(n), np.zeros(n)], -1)
    app_b = J.matvec_t(R, app_e)
    return {"awa_deg": J.degrees(J.arctan2(s * app_b[:, 1], -app_b[:, 0])),
            "aws_mps": J.hypot(app_b[:, 0], app_b[:, 1]), "tws_sail_mps": tws_top.copy(),
            "vmg_mps": u * J.cos(beta)}


def _sails_of(models, groups, boat, s, v, R, out, extrapolate):
    """:func:`_sails` of every group of rows with its own sail set."""
    if len(groups) == 1:
        return _sails(models.sail(groups[0][0]), boat, s, v, R, out, extrapolate)
    n = R.shape[0]
    f_sail, m_sail, out["twist_applied_deg"] = J.zeros_like(R, (n, 3)), J.zeros_like(R, (n, 3)), J.zeros_like(R, (n,))
    for name, rows in groups:
        sub = {k: out[k][rows] for k in ("awa_deg", "aws_mps")}
        f_sail[rows], m_sail[rows] = _sails(models.sail(name), boat, s, {k: v[k][rows] for k in ("flat", "twist_deg")},
                                            R[rows], sub, extrapolate)
        out["twist_applied_deg"][rows] = sub["twist_applied_deg"]
    return f_sail, m_sail


def _sails(sail, boat, s, v, R, out, extrapolate):
    """Sail force and moment about ``O`` in ``XYZ``; the twist that acts goes into ``out``."""
    awa = out["awa_deg"]
    # Twist acts only where the pack's twist rates hold (the sail model says where, issue 13).
    twist = sail.applied_twist(awa, v["flat"], v["twist_deg"])
    f_c, m_c = sail.wrench(awa, out["aws_mps"], v["flat"], twist, extrapolate=extrapolate)
    f_b = f_c * np.array([1.0, s, 1.0])
    m_b = m_c * np.array([s, 1.0, s])
    m_b = m_b + J.cross(np.asarray(boat.rig_origin_m, float), f_b)
    out["twist_applied_deg"] = twist
    return J.matvec(R, f_b), J.matvec(R, m_b)


def _foils(models, boat, s, v, R, f_total, m_total, out, extrapolate) -> None:
    """Add the four foils' forces and moments; their fly heights, leeways and forces go into ``out``."""
    n, u = v["u_mps"].size, v["u_mps"]
    span = R[:, :, 2]
    s_hat = J.stack([np.zeros(n), span[:, 1], span[:, 2]], -1)
    s_hat = s_hat / J.norm(s_hat)
    l_hat = J.stack([np.zeros(n), -s * s_hat[:, 2], s * s_hat[:, 1]], -1)
    # One model call per foil kind: leeward and windward foil are stacked rows.
    for role, pair in (("daggerboard", FOILS[:2]), ("rudder", FOILS[2:])):
        spec, model = getattr(boat, role), getattr(models, role)
        fly_mm, lws, pitches, points = [], [], [], []
        for key, _, which, pitch_var, adds_ra in pair:
            sy = which * s
            origin = np.array([spec.origin_m[0], sy * abs(spec.origin_m[1]), spec.origin_m[2]])
            points.append(np.array([spec.force_point_m[0], sy * abs(spec.force_point_m[1]),
                                    spec.force_point_m[2]]))
            fly_mm.append(1000.0 * (v["fly_m"] + J.apply_const(R[:, 2, :], origin)))
            lws.append(v["leeway_deg"] + (v["rudder_angle_deg"] if adds_ra else 0.0))
            pitches.append(v[pitch_var])
        lift, drag, side_f = model.forces(J.concatenate([u, u]), J.concatenate(lws),
                                          J.concatenate(pitches), J.concatenate(fly_mm),
                                          extrapolate=extrapolate)
        for i, (key, *_rest) in enumerate(pair):
            rows = slice(i * n, (i + 1) * n)
            li, di, si = lift[rows], drag[rows], side_f[rows]
            f = li[:, None] * l_hat + si[:, None] * s_hat
            f[:, 0] -= di  # drag along -X, the water flow
            f_total += f
            m_total += J.cross(J.apply_const(R, points[i]), f)
            out[f"fly_{key}_mm"], out[f"leeway_{key}_deg"] = fly_mm[i], lws[i]
            out[f"lift_{key}_n"], out[f"drag_{key}_n"], out[f"vertical_{key}_n"] = li, di, f[:, 2]


def _hulls(models, boat, s, v, R, f_total, m_total, out, extrapolate) -> None:
    """Add both hulls' buoyancy and resistance, each of its own immersion (fly height and heel)."""
    n, u = v["u_mps"].size, v["u_mps"]
    sides = (("lee", +1), ("wind", -1))
    p_h = [J.apply_const(R, np.array([boat.hull_x_m, which * s * boat.hull_y_m, 0.0])) for _, which in sides]
    immersion = [-(v["fly_m"] + p[:, 2]) for p in p_h]
    vol = [hull_buoyancy(boat, d) for d in immersion]
    # One model call for both hulls (stacked rows): a call costs about the same for 2n rows as for n.
    res = models.hull.resistance(J.concatenate([u, u]), J.concatenate(vol), extrapolate=extrapolate)
    for i, (key, _) in enumerate(sides):
        res_h = res[i * n:(i + 1) * n]
        f_h = J.stack([-res_h, np.zeros(n), boat.rho_water_kgm3 * boat.g_mps2 * vol[i]], -1)
        f_total += f_h
        m_total += J.cross(p_h[i], f_h)
        out[f"buoyancy_{key}_m3"], out[f"hull_immersion_{key}_m"] = vol[i], immersion[i]
        out[f"hull_resistance_{key}_n"] = res_h
