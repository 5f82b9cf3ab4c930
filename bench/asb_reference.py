"""Independent lifting-surface reference numbers from AeroSandbox's ``VortexLatticeMethod``.

    .venv/bin/pip install -r requirements-bench.lock      (AeroSandbox is a benchmark-only extra)
    .venv/bin/python bench/asb_reference.py               (writes tests/data/panel_reference.json)

For each validation wing (rectangular AR 4, 6, 8, 12 and a tapered wing with
washout) AeroSandbox is run on a sequence of lattices, each twice as fine as
the last in both directions, and its lift and (near-field) induced-drag
coefficients are Richardson-extrapolated to an infinitely fine lattice with the
order observed on the three finest levels. ``tests/test_panel_reference.py``
compares coefpack.panel against these numbers without needing AeroSandbox.

AeroSandbox's wing lies in its x-y plane (x downstream, y span, z up); the
same wing in coefpack's boat axes stands on its span: ``asb (x, y, z) =
(-x, z, y)``. The sections are placed at exactly the spanwise nodes of
coefpack's full-span cosine lattice (each AeroSandbox half wing gets
half-cosine stations, ``spanwise_resolution=1``), and the script checks that
the two lattices' leading and trailing edges coincide before it records a
number. Output is deterministic (no timestamps).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "tests" / "data" / "panel_reference.json"

# Lattices (chordwise, spanwise per half wing) of the refinement sequence.
LEVELS = ((4, 8), (8, 16), (16, 32))
ALPHA_DEG = 5.0
CASES = (
    {"name": "rect_ar4", "span_m": 4.0, "root_chord_m": 1.0, "tip_chord_m": 1.0, "washout_deg": 0.0},
    {"name": "rect_ar6", "span_m": 6.0, "root_chord_m": 1.0, "tip_chord_m": 1.0, "washout_deg": 0.0},
    {"name": "rect_ar8", "span_m": 8.0, "root_chord_m": 1.0, "tip_chord_m": 1.0, "washout_deg": 0.0},
    {"name": "rect_ar12", "span_m": 12.0, "root_chord_m": 1.0, "tip_chord_m": 1.0, "washout_deg": 0.0},
    {"name": "taper0.4_ar8_washout4", "span_m": 8.0, "root_chord_m": 1.428571428571,
     "tip_chord_m": 0.571428571429, "washout_deg": 4.0},
)


def asb_wing(case: dict, n_half: int):
    """AeroSandbox airplane of ``case`` with sections at half-cosine stations (asb axes)."""
    import aerosandbox as asb

    frac = np.sin(0.5 * np.pi * np.arange(n_half + 1) / n_half)   # 0 at root .. 1 at tip
    chord = case["root_chord_m"] + frac * (case["tip_chord_m"] - case["root_chord_m"])
    t = np.radians(case["washout_deg"]) * frac
    # coefpack interpolates the leading edge linearly between its root and tip sections.
    t_tip = np.radians(case["washout_deg"])
    le_root = np.array([-0.25 * case["root_chord_m"], 0.0, 0.0])
    le_tip = np.array([-0.25 * case["tip_chord_m"] * np.cos(t_tip), 0.5 * case["span_m"],
                       -0.25 * case["tip_chord_m"] * np.sin(t_tip)])
    xsecs = [asb.WingXSec(xyz_le=le_root + f * (le_tip - le_root), chord=c, twist=-np.degrees(a),
                          airfoil=asb.Airfoil("naca0012"))
             for f, c, a in zip(frac, chord, t)]
    wing = asb.Wing(name="wing", xsecs=xsecs, symmetric=True)
    area = 0.5 * case["span_m"] * (case["root_chord_m"] + case["tip_chord_m"])
    return asb.Airplane(name=case["name"], xyz_ref=[0, 0, 0], wings=[wing], s_ref=area,
                        c_ref=area / case["span_m"], b_ref=case["span_m"])


def check_same_geometry(case: dict, airplane, n_half: int) -> float:
    """Largest distance (m) between the AeroSandbox and coefpack leading/trailing-edge nodes."""
    from coefpack.panel.geometry import build_lattice, wing_sections

    lat = build_lattice(wing_sections(case["span_m"], case["root_chord_m"], case["tip_chord_m"],
                                      case["washout_deg"]), n_chord=1, n_span=2 * n_half)
    ours = lat.grid_m[0][[0, -1]].reshape(-1, 3)                     # LE and TE nodes
    ours_asb = np.column_stack([-ours[:, 0], ours[:, 2], ours[:, 1]])
    wing = airplane.wings[0]
    le = np.array([x.xyz_le for x in wing.xsecs])
    te = np.array(wing.mesh_line(x_nondim=1.0))
    theirs = np.concatenate([le, te])
    theirs = np.concatenate([theirs, theirs * np.array([1.0, -1.0, 1.0])])
    d = np.linalg.norm(ours_asb[:, None] - theirs[None], axis=2).min(axis=1)
    return float(d.max())


def asb_coefficients(case: dict, n_chord: int, n_half: int) -> dict:
    """``CL`` and ``CD`` (inviscid, near-field) of AeroSandbox's VLM on one lattice."""
    import aerosandbox as asb

    airplane = asb_wing(case, n_half)
    mismatch = check_same_geometry(case, airplane, n_half)
    # AeroSandbox twists about the quarter-chord line projected on its y-z plane, which tilts
    # a little where the leading edge moves; coefpack rotates about the span axis. The nodes
    # then differ by ~1e-4 chord, far below the 1e-2 tolerances checked against these numbers.
    if mismatch > 1e-3 * case["root_chord_m"]:
        raise RuntimeError(f"{case['name']}: AeroSandbox and coefpack lattices differ by {mismatch:.3g} m")
    vlm = asb.VortexLatticeMethod(airplane, asb.OperatingPoint(velocity=10.0, alpha=ALPHA_DEG),
                                  spanwise_resolution=1, chordwise_resolution=n_chord)
    out = vlm.run()
    q = vlm.op_point.dynamic_pressure()
    d_trefftz = trefftz_drag_n(vlm.left_vortex_vertices, vlm.right_vortex_vertices,
                               vlm.vortex_strengths, vlm.op_point.atmosphere.density())
    return {"n_chord": n_chord, "n_span_half": n_half, "n_panels": int(len(vlm.vortex_strengths)),
            "cl": float(out["CL"]), "cdi_nearfield": float(out["CD"]),
            "cdi": float(d_trefftz / (q * airplane.s_ref)), "node_mismatch_m": round(mismatch, 9)}


def trefftz_drag_n(left_m, right_m, gamma, rho_kgm3: float) -> float:
    """Induced drag (N) of a horseshoe system with legs along +x, in the Trefftz plane x = const.

    Each leg is a 2-D point vortex in the y-z plane (the right leg +gamma, the
    left -gamma, both about +x); each bound leg feels half the far-wake
    velocity there, so ``D = rho sum gamma ((w/2) x l) . x``. Written here,
    independently of coefpack, so the reference does not lean on the code it
    checks.
    """
    yz_leg = np.concatenate([left_m[:, 1:], right_m[:, 1:]])
    g_leg = np.concatenate([-gamma, gamma])
    mid = 0.5 * (left_m[:, 1:] + right_m[:, 1:])
    r = mid[:, None, :] - yz_leg[None]
    r2 = np.sum(r * r, axis=2)
    k = g_leg[None] / (2.0 * np.pi * r2)
    w_y = np.sum(-k * r[..., 1], axis=1)
    w_z = np.sum(k * r[..., 0], axis=1)
    l_vec = right_m - left_m
    return float(rho_kgm3 * np.sum(gamma * 0.5 * (w_y * l_vec[:, 2] - w_z * l_vec[:, 1])))


def richardson(values, ratio: float = 2.0) -> dict:
    """Extrapolate the last three of ``values`` (lattices refined by ``ratio``) to zero spacing."""
    f1, f2, f3 = values[-3:]
    observed = float(np.log(abs((f1 - f2) / (f3 - f2))) / np.log(ratio)) if f3 != f2 else np.inf
    # A non-monotone or erratic sequence has no meaningful observed order: assume first order
    # (the VLM's nominal order on these lattices) and say so.
    p = observed if 0.5 <= observed <= 4.0 else 1.0
    correction = (f3 - f2) / (ratio ** p - 1.0)
    return {"value": float(f3 + correction), "order": p, "observed_order": observed,
            "order_assumed": bool(p != observed), "finest": float(f3),
            "relative_correction": float(correction / f3)}


def reference() -> dict:
    """All cases: lattice sequence, AeroSandbox coefficients and their extrapolation."""
    import aerosandbox as asb

    cases = []
    for case in CASES:
        runs = [asb_coefficients(case, nc, nh) for nc, nh in LEVELS]
        cases.append({**case, "alpha_deg": ALPHA_DEG, "runs": runs,
                      "cl": richardson([r["cl"] for r in runs]),
                      "cdi": richardson([r["cdi"] for r in runs]),
                      "cdi_nearfield_finest": runs[-1]["cdi_nearfield"]})
    return {"source": "AeroSandbox VortexLatticeMethod, horseshoes, legs along the chord plane (+x), "
                      "cosine spacing both ways; cl from AeroSandbox (Kutta-Joukowski); cdi in the "
                      "Trefftz plane from AeroSandbox's circulations (bench/asb_reference.py, because "
                      "AeroSandbox's own near-field drag does not converge monotonically; its finest "
                      "value is kept as cdi_nearfield_finest); both Richardson-extrapolated over the "
                      "three lattices of each case",
            "aerosandbox_version": asb.__version__, "axes": "asb (x, y, z) = coefpack (-x, z, y)",
            "reference_area": "trapezoid planform area, span * (root + tip) / 2",
            "cases": cases}


def main() -> None:
    data = reference()
    OUT.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    for c in data["cases"]:
        print(f"{c['name']:24s} CL {c['cl']['value']:.5f} (order {c['cl']['order']:.2f})  "
              f"CDi {c['cdi']['value']:.6f} (order {c['cdi']['order']:.2f})")
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
