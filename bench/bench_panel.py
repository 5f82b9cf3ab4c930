"""Benchmark of coefpack.panel against AeroSandbox's VortexLatticeMethod, side by side.

    .venv/bin/python bench/bench_panel.py      (prints the figures; nothing is written)

The lattice is the demo main and jib (raw_data/nacra17-demo) with 10 chordwise
and 100 spanwise panels each, 2000 in all. To give both codes the same linear
problem the sails are flat and untwisted (chords along -x, the form in which
AeroSandbox's horseshoe legs, straight from the quarter chords along its body
axis, lie in the surfaces), the jib is moved 0.5 m to windward so that its
wake clears the main, and coefpack's trailing legs run along -x too (a wake
flow at awa = 0, the onset at ``AWA_DEG``). AeroSandbox gets sections at
exactly coefpack's spanwise nodes (``spanwise_resolution=1``) and the same
cosine chordwise spacing. No image plane (AeroSandbox has none).

Figures (seconds are wall-clock medians of ``REPEAT`` runs):

* ``coefpack.cold_s``: lattice, influence matrix, LU factorization and forces
  (Kutta-Joukowski on every bound filament, Trefftz drag) for one onset;
* ``coefpack.warm_first_s``: the second onset angle on the same lattice (the
  factorization reused; the bound-filament influence matrix is built);
* ``coefpack.warm_s``: every further onset (back-substitution and forces from
  the kept matrices only);
* ``coefpack.lu_s`` and the achieved GFLOP/s of the LU, counted as
  ``2 n^3 / 3`` flops;
* ``aerosandbox.run_s``: one ``VortexLatticeMethod.run()`` (its meshing,
  influence matrix, dense solve and forces), the unit it offers per solve;
* ``speedup_cold`` and ``speedup_warm`` (AeroSandbox time / ours) and the lift
  agreement ``cl_relative_difference``;
* the twist-rate sweep of the demo rig (5 twists, each trimmed to a lift
  coefficient, at the pipeline's default 10 x 40 lattice with the water-plane image).
"""

from __future__ import annotations

import json
import statistics
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.linalg as la

from coefpack.panel import forces, geometry
from coefpack.panel.solver import OnsetFlow, Solver

ROOT = Path(__file__).resolve().parents[1]
DEMO_CSV = ROOT / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv"
N_CHORD, N_SPAN = 10, 100
AWA_DEG = 8.0
JIB_WINDWARD_M = 0.5
REPEAT = 3


def bench_sections() -> geometry.Sections:
    """The demo planform, flat and untwisted, jib moved to windward (see the module docstring)."""
    sec = geometry.read_sections_csv(DEMO_CSV)
    out = []
    for s in sec.surfaces:
        d = np.tile([-1.0, 0.0, 0.0], (len(s.chord_m), 1))
        le = s.le_m + ([0.0, -JIB_WINDWARD_M, 0.0] if s.name == "jib" else 0.0)
        out.append(replace(s, le_m=le, direction=d, camber=np.zeros_like(s.camber)))
    return replace(sec, surfaces=tuple(out))


def _median_time(fn, repeat=REPEAT):
    times, value = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), value


def coefpack_figures(sections) -> dict:
    wake = OnsetFlow(awa_deg=0.0)

    def cold():
        lattice = geometry.build_lattice(sections, N_CHORD, N_SPAN)
        s = Solver(lattice, wake)
        return s, forces.evaluate(s, OnsetFlow(awa_deg=AWA_DEG))

    cold_s, (solver, result) = _median_time(cold)
    # The second onset on a lattice builds the bound-filament influence matrix; later ones reuse it.
    warm_first_s, _ = _median_time(lambda: forces.evaluate(solver, OnsetFlow(awa_deg=AWA_DEG + 1.0)), repeat=1)
    warm_s, warm = _median_time(lambda: forces.evaluate(solver, OnsetFlow(awa_deg=AWA_DEG + 1.0)))
    n = solver.lattice.n_panels
    assembly_s, _ = _median_time(lambda: solver.normal_influence(solver.lattice.collocation_m,
                                                                 solver.lattice.normal))
    lu_s, _ = _median_time(lambda: la.lu_factor(solver.aic, check_finite=False))
    solve_s, _ = _median_time(lambda: solver.circulation(OnsetFlow(awa_deg=AWA_DEG + 1.0)), repeat=10)
    flops = 2.0 * n ** 3 / 3.0
    return {"n_panels": n, "cold_s": cold_s, "warm_first_s": warm_first_s, "warm_s": warm_s, "assembly_s": assembly_s, "lu_s": lu_s,
            "back_substitution_s": solve_s, "lu_flops": flops, "lu_gflops": flops / lu_s / 1e9,
            "cl": result.cl, "cdi": result.cdi, "cl_warm": warm.cl}


def aerosandbox_airplane(sections):
    """The same lattice as AeroSandbox wings (asb axes: (x, y, z) = coefpack (-x, z, y))."""
    import aerosandbox as asb

    wings = []
    eta = geometry.cosine_spacing(N_SPAN)
    for s in sections.surfaces:
        le, chord_vec, _, _ = geometry.stations(s, eta)
        chord = np.linalg.norm(chord_vec, axis=1)
        xsecs = [asb.WingXSec(xyz_le=[-p[0], p[2], p[1]], chord=c, airfoil=asb.Airfoil("naca0012"))
                 for p, c in zip(le, chord)]
        wings.append(asb.Wing(name=s.name, xsecs=xsecs, symmetric=False))
    area = float(geometry.build_lattice(sections, 1, N_SPAN).surface_area_m2().sum())
    return asb.Airplane(name="demo rig", wings=wings, s_ref=area, c_ref=1.0, b_ref=1.0), area


def aerosandbox_figures(sections) -> dict:
    try:
        import aerosandbox as asb
    except ImportError as exc:
        return {"skipped": f"aerosandbox not importable ({exc}); "
                           "install it with .venv/bin/pip install -r requirements-bench.lock"}
    airplane, _ = aerosandbox_airplane(sections)

    def one():
        vlm = asb.VortexLatticeMethod(airplane, asb.OperatingPoint(velocity=1.0, alpha=AWA_DEG),
                                      spanwise_resolution=1, chordwise_resolution=N_CHORD)
        return vlm, vlm.run()

    run_s, (vlm, out) = _median_time(one)
    return {"version": asb.__version__, "n_panels": int(len(vlm.vortex_strengths)), "run_s": run_s,
            "cl": float(out["CL"]), "cdi_nearfield": float(out["CD"])}


def twist_sweep_figures() -> dict:
    """The demo rig's twist-rate sweep: 5 twists, each trimmed to cl = 1.5, 10 x 40 lattice, image plane."""
    sec = geometry.read_sections_csv(DEMO_CSV)
    twist = np.linspace(0.0, 20.0, 5)

    def sweep():
        out = [forces.run_case(geometry.twisted(sec, t), OnsetFlow(awa_deg=25.0), mirror_z_m=0.0,
                               n_chord=10, n_span=40, cl_target=1.5) for t in twist]
        return [c.result for c in out], sum(c.factorizations for c in out)

    sweep_s, (results, n_fact) = _median_time(sweep, repeat=1)
    cdi = np.array([r.cdi for r in results])
    vce = np.array([r.z_ce_m for r in results]) / 9.86
    return {"twist_deg": twist.tolist(), "seconds": sweep_s, "factorizations": n_fact,
            "dcdi_dtwist_per_deg": float(np.polyfit(twist, cdi, 1)[0]),
            "dvce_dtwist_per_deg": float(np.polyfit(twist, vce, 1)[0])}


def run() -> dict:
    sections = bench_sections()
    ours = coefpack_figures(sections)
    theirs = aerosandbox_figures(sections)
    out = {"lattice": {"n_chord": N_CHORD, "n_span": N_SPAN, "surfaces": ["main", "jib"],
                       "awa_deg": AWA_DEG, "image_plane": None},
           "coefpack": ours, "aerosandbox": theirs, "twist_sweep": twist_sweep_figures()}
    if "run_s" in theirs:
        out["speedup_cold"] = theirs["run_s"] / ours["cold_s"]
        out["speedup_warm"] = theirs["run_s"] / ours["warm_s"]
        out["cl_relative_difference"] = ours["cl"] / theirs["cl"] - 1.0
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=1, sort_keys=True))
