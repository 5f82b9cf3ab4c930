"""AeroSandbox reference numbers for sails on the image plane (issue 18 item 2).

    .venv/bin/pip install -r requirements-bench.lock      (AeroSandbox is a benchmark-only extra)
    .venv/bin/python bench/asb_sail_reference.py          (writes tests/data/panel_sail_reference.json)

Each case is a sail (or two) standing on the water plane with a foot gap, built
in coefpack's boat axes by :func:`sail_sections` and given to AeroSandbox 4.2.10's
``VortexLatticeMethod`` in its axes, ``asb (x, y, z) = coefpack (-x, z, y)``:
the sail's height is AeroSandbox's span, and a ``symmetric=True`` wing mirrors
it in ``y = 0``, which is coefpack's image plane ``z = 0``. Sections sit at the
spanwise nodes of coefpack's cosine lattice (``spanwise_resolution=1``), the
camber is NACA ``m500`` (max camber ``m`` % at half chord: exactly coefpack's
parabola ``4 f xi (1 - xi)``), and the script checks that both codes' lattice
nodes coincide before it records a number.

AeroSandbox's horseshoe lattice is linear in the onset: the circulations and
the velocities at the bound legs are linear in ``(cos a, sin a)``, so every
panel force is a quadratic form in them, known exactly from three runs. From
those the script evaluates, at any angle: ``cl`` (lift of the real sail on its
area, the mirror's equal share left out), the Trefftz-plane induced drag of its
legs (along +x, plane ``x = const``, computed here from AeroSandbox's
circulations as ``bench/asb_reference.py`` does) and ``z_ce`` (lift-weighted
height of the bound-leg centres of the real sail), and solves the angle that
trims to ``CL_TARGET``. Each figure is Richardson-extrapolated over three
lattices refined by two both ways. Output is deterministic (no timestamps).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from asb_reference import richardson  # noqa: E402  (the same extrapolation as the wing references)

OUT = ROOT / "tests" / "data" / "panel_sail_reference.json"
LEVELS = ((4, 10), (8, 20), (16, 40))       # chordwise, spanwise per sail
ALPHA_MID_DEG = 10.0                        # fixed-angle figures: this incidence at half height
CL_TARGET = 1.0                             # trimmed figures
FIT_ALPHAS_DEG = (-10.0, 5.0, 20.0)         # three runs fix the quadratic form
SAIL = {"foot_chord_m": 3.0, "head_chord_m": 1.0, "height_m": 9.0}
CASES = (
    {"name": "sail_gap0.3_twist0", "gap_m": 0.3, "camber": 0.0, "twist_deg": 0.0},
    {"name": "sail_gap0.3_twist10", "gap_m": 0.3, "camber": 0.0, "twist_deg": 10.0},
    {"name": "sail_gap0.3_twist20", "gap_m": 0.3, "camber": 0.0, "twist_deg": 20.0},
    {"name": "sail_gap1.0_twist10", "gap_m": 1.0, "camber": 0.0, "twist_deg": 10.0},
    {"name": "sail_gap0.3_camber0.06_twist10", "gap_m": 0.3, "camber": 0.06, "twist_deg": 10.0},
    {"name": "main_jib_0.3_leeward", "gap_m": 0.3, "camber": 0.0, "twist_deg": 10.0, "jib_offset_m": 0.3},
    {"name": "main_jib_0.5_leeward_camber0.06", "gap_m": 0.3, "camber": 0.06, "twist_deg": 10.0,
     "jib_offset_m": 0.5},
)
JIB = {"x_le_m": 2.4, "foot_chord_m": 2.0, "head_chord_m": 0.4, "height_m": 6.5}


def _surface_rows(name, x_le, y_le, foot, head, gap, height, camber, twist_deg):
    z = np.array([gap, gap + height])
    chord = np.array([foot, head])
    t = np.radians([0.0, twist_deg])
    le = np.column_stack([np.full(2, x_le), np.full(2, y_le), z])
    te = le + chord[:, None] * np.column_stack([-np.cos(t), np.sin(t), np.zeros(2)])
    return name, le, te, np.full(2, camber)


def sail_sections(case: dict):
    """coefpack Sections of a case: a straight luff at x = 0, chords linear foot to head,
    twist linear in height about the luff (the head ``twist_deg`` less incidence)."""
    from coefpack.panel.geometry import Sections, make_surface

    rows = [_surface_rows("main", 0.0, 0.0, SAIL["foot_chord_m"], SAIL["head_chord_m"], case["gap_m"],
                          SAIL["height_m"], case["camber"], case["twist_deg"])]
    if "jib_offset_m" in case:
        rows.append(_surface_rows("jib", JIB["x_le_m"], case["jib_offset_m"], JIB["foot_chord_m"],
                                  JIB["head_chord_m"], case["gap_m"], JIB["height_m"], case["camber"],
                                  case["twist_deg"]))
    return Sections("<sail>", tuple(make_surface(n, le, te, c, "<sail>") for n, le, te, c in rows))


def asb_airplane(sections, n_span: int):
    """AeroSandbox airplane with sections at coefpack's lattice stations, its axes."""
    import aerosandbox as asb

    from coefpack.panel.geometry import cosine_spacing, stations

    wings = []
    for surf in sections.surfaces:
        le, chord_vec, camber, _ = stations(surf, cosine_spacing(n_span))
        chord = np.linalg.norm(chord_vec, axis=1)
        twist = -np.degrees(np.arctan2(chord_vec[:, 1], -chord_vec[:, 0]))
        xsecs = [asb.WingXSec(xyz_le=[-p[0], p[2], p[1]], chord=float(c), twist=float(t),
                              airfoil=asb.Airfoil(f"naca{int(round(100 * f))}500" if f > 0 else "naca0000"))
                 for p, c, t, f in zip(le, chord, twist, camber)]
        wings.append(asb.Wing(name=surf.name, xsecs=xsecs, symmetric=True))
    area = float(sum(0.5 * np.sum((s.chord_m[1:] + s.chord_m[:-1]) * np.diff(s.le_m[:, 2]))
                     for s in sections.surfaces))
    return asb.Airplane(name="sail", xyz_ref=[0, 0, 0], wings=wings, s_ref=2.0 * area, c_ref=1.0, b_ref=1.0)


def node_mismatch_m(sections, vlm, n_chord: int, n_span: int) -> float:
    """Largest distance (m) from an AeroSandbox panel corner of the real sail to coefpack's grid."""
    from coefpack.panel.geometry import build_lattice

    lat = build_lattice(sections, n_chord, n_span)
    ours = np.concatenate([g.reshape(-1, 3) for g in lat.grid_m])
    ours = np.column_stack([-ours[:, 0], ours[:, 2], ours[:, 1]])
    theirs = np.concatenate([vlm.front_left_vertices, vlm.back_left_vertices])
    theirs = theirs[theirs[:, 1] > 0.0]
    return float(np.linalg.norm(theirs[:, None] - ours[None], axis=2).min(axis=1).max())


def asb_runs(sections, n_chord: int, n_span: int):
    """Per-panel forces, circulations and geometry of three runs (the quadratic form's data)."""
    import aerosandbox as asb

    airplane = asb_airplane(sections, n_span)
    runs = []
    for alpha in FIT_ALPHAS_DEG:
        vlm = asb.VortexLatticeMethod(airplane, asb.OperatingPoint(velocity=1.0, alpha=alpha),
                                      spanwise_resolution=1, chordwise_resolution=n_chord)
        vlm.run()
        runs.append((np.array(vlm.forces_geometry), np.array(vlm.vortex_strengths)))
    mismatch = node_mismatch_m(sections, vlm, n_chord, n_span)
    # Flat sails coincide exactly; on a cambered one AeroSandbox offsets the camber in the
    # section plane, coefpack normal to the chord and the quarter-chord line (1.2 mm here).
    if mismatch > 1e-3 * SAIL["foot_chord_m"]:
        raise RuntimeError(f"AeroSandbox and coefpack lattices differ by {mismatch:.3g} m")
    geo = {"left": np.array(vlm.left_vortex_vertices), "right": np.array(vlm.right_vortex_vertices),
           "centre": np.array(vlm.vortex_centers), "rho": float(vlm.op_point.atmosphere.density()),
           "area": airplane.s_ref / 2.0, "mismatch": mismatch}
    return runs, geo


def quadratic_form(runs):
    """Per-panel force coefficients ``(F_cc, F_cs, F_ss)`` and circulations ``(G_c, G_s)``."""
    a = np.radians(FIT_ALPHAS_DEG)
    basis = np.column_stack([np.cos(a) ** 2, np.cos(a) * np.sin(a), np.sin(a) ** 2])
    forces = np.stack([f for f, _ in runs])                                # (3, panels, 3)
    coef = np.linalg.solve(basis, forces.reshape(3, -1)).reshape(forces.shape)
    g = np.stack([g for _, g in runs])                                     # (3, panels)
    g_cs = np.linalg.lstsq(np.column_stack([np.cos(a), np.sin(a)]), g, rcond=None)[0]
    return coef, g_cs


def trefftz_drag_n(left_m, right_m, gamma, rho_kgm3: float) -> float:
    """Induced drag (N) of horseshoes with legs along +x, in the plane x = const, real and
    mirror halves alike (see ``bench/asb_reference.py``)."""
    yz_leg = np.concatenate([left_m[:, 1:], right_m[:, 1:]])
    g_leg = np.concatenate([-gamma, gamma])
    mid = 0.5 * (left_m[:, 1:] + right_m[:, 1:])
    r = mid[:, None, :] - yz_leg[None]
    k = g_leg[None] / (2.0 * np.pi * np.sum(r * r, axis=2))
    w_y, w_z = np.sum(-k * r[..., 1], axis=1), np.sum(k * r[..., 0], axis=1)
    l_vec = right_m - left_m
    return float(rho_kgm3 * np.sum(gamma * 0.5 * (w_y * l_vec[:, 2] - w_z * l_vec[:, 1])))


def figures_at(alpha_deg: float, coef, g_cs, geo) -> dict:
    a = np.radians(alpha_deg)
    c, s = np.cos(a), np.sin(a)
    f = c * c * coef[0] + c * s * coef[1] + s * s * coef[2]
    lift_dir = np.array([-s, 0.0, c])
    lift = f @ lift_dir
    real = geo["centre"][:, 1] > 0.0
    q = 0.5 * geo["rho"]
    drag = 0.5 * trefftz_drag_n(geo["left"], geo["right"], c * g_cs[0] + s * g_cs[1], geo["rho"])
    return {"cl": float(lift[real].sum() / (q * geo["area"])),
            "cdi": float(drag / (q * geo["area"])),
            "z_ce_m": float(np.sum(geo["centre"][real, 1] * lift[real]) / lift[real].sum())}


def alpha_deg(case: dict) -> float:
    """Onset angle (deg) of the fixed-angle figures: ALPHA_MID_DEG of incidence half-way up."""
    return ALPHA_MID_DEG + 0.5 * case["twist_deg"]


def level(case: dict, n_chord: int, n_span: int) -> dict:
    sections = sail_sections(case)
    runs, geo = asb_runs(sections, n_chord, n_span)
    coef, g_cs = quadratic_form(runs)
    fixed = figures_at(alpha_deg(case), coef, g_cs, geo)
    alpha = brentq(lambda x: figures_at(x, coef, g_cs, geo)["cl"] - CL_TARGET, 0.0, 40.0, xtol=1e-12)
    trimmed = figures_at(alpha, coef, g_cs, geo)
    return {"n_chord": n_chord, "n_span": n_span, "node_mismatch_m": round(geo["mismatch"], 12),
            "at_alpha": fixed, "trimmed": {"alpha_deg": float(alpha), "cdi": trimmed["cdi"],
                                           "z_ce_m": trimmed["z_ce_m"]}}


def reference() -> dict:
    import aerosandbox as asb

    cases = []
    for case in CASES:
        runs = [level(case, nc, ns) for nc, ns in LEVELS]
        ext = {"at_alpha": {k: richardson([r["at_alpha"][k] for r in runs]) for k in ("cl", "cdi", "z_ce_m")},
               "trimmed": {k: richardson([r["trimmed"][k] for r in runs]) for k in ("alpha_deg", "cdi", "z_ce_m")}}
        cases.append({**case, "alpha_deg": alpha_deg(case), "runs": runs, "extrapolated": ext})
        print(case["name"], {k: round(v["value"], 5) for k, v in ext["at_alpha"].items()},
              {k: round(v["value"], 5) for k, v in ext["trimmed"].items()}, flush=True)
    return {"source": "AeroSandbox VortexLatticeMethod (horseshoes, legs along +x, forces on the bound legs), "
                      "symmetric wing = sail and its image in the water plane; Richardson-extrapolated over the "
                      "lattices of each case (bench/asb_sail_reference.py)",
            "aerosandbox_version": asb.__version__, "axes": "asb (x, y, z) = coefpack (-x, z, y)",
            "cl_target": CL_TARGET, "sail": SAIL, "jib": JIB,
            "reference_area": "planform area of the real sails (trapezoids), the image excluded",
            "cases": cases}


def main() -> None:
    data = reference()
    OUT.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
