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

Figures: every time is ``{"min", "median", "max"}`` seconds over ``REPEAT`` wall-clock
runs (quote the median; the spread says how busy the shared machine was), and
``load_average`` gives the 1-, 5- and 15-minute load before and after the area ran:

* ``coefpack.cold_s``: one cold case through the public path: lattice,
  solver (wake checks, influence matrix, LU factorization) and forces
  (Kutta-Joukowski on every bound filament, Trefftz drag) for one onset;
  nothing is kept between cold runs;
* ``coefpack.breakdown_s``: the same cold case stage by stage, each stage
  timed on its own (``lattice``, ``wake_checks``, ``assembly``, ``lu``,
  ``forces`` = the first ``forces.evaluate`` on a fresh solver, ``total`` of the
  medians) and ``ratio_to_lu``: the cold median over the LU median, the LU of
  ``n`` being the floor of any dense-matrix lattice (issue 19 asks for at most 2);
* ``coefpack.warm_first_s``: the second onset on the same lattice (the
  factorization reused, forces by direct Biot-Savart), ``warm_matrix_s`` the
  third (it builds the bound-filament influence matrix, see
  ``Solver.bound_velocity``) and ``warm_s`` every further onset
  (back-substitution and forces from the kept matrices only);
* ``coefpack.lu``: the achieved GFLOP/s of the LU counted as ``2 n^3 / 3``
  flops, as the solver runs it (one BLAS thread) and with the default BLAS
  threads, beside ``dgemm``: a 2000 x 2000 matrix product (``2 n^3`` flops)
  in the same run, one thread and default threads, the machine's practical peak;
* ``aerosandbox.run_s``: one ``VortexLatticeMethod.run()`` (its meshing,
  influence matrix, dense solve and forces), the unit it offers per solve,
  each right after a coefpack cold case (``aerosandbox.coefpack_cold_s``) so
  that both see the same load; ``speedup_cold`` is the ratio of each such
  pair (min/median/max over the pairs), ``speedup_warm`` the median
  AeroSandbox run over the median further onset, and
  ``cl_relative_difference`` the lift agreement;
* ``cli``: ``coefpack panel sailplan.csv --awa-deg 25`` as a whole process
  (interpreter start, imports, the default 10 x 40 lattice with the image
  plane, printing) beside its anchor, a Python that imports numpy and exits,
  alternated (``ratio`` per pair);
* the twist-rate sweep of the demo rig (5 twists, each trimmed to a lift
  coefficient, at the pipeline's default 10 x 40 lattice with the water-plane image);
* ``numba``: its start-up in a fresh interpreter (import, first call loading the cached
  machine code; CPU seconds), paid once per process, and the cold case on the numpy
  kernels (``cold_numpy_s``) beside the table's choice (``kernels.KERNELS``, numba for
  2,000 panels once its start-up is paid, as here);
* ``cold_row``: the cold case, the one-thread LU of its matrix and the cold case of the
  checkout before, alternated round by round (``ratio_to_lu`` pair by pair);
* ``issue19``: the rows of issue 19's table in the shape of docs/benchmarks.md, each
  ``now`` beside its anchor and, when ``COEFPACK_BENCH_BEFORE`` (bench/table.py)
  names a checkout with its own ``.venv``, ``before``: that checkout's code timed in the
  same run, alternated with ``now`` (the cold case in a subprocess after a warm-up).

``run()`` is the quick mode (3 repeats, about a minute); ``bench_panel.py --full`` repeats 7 times.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import scipy.linalg as la
from threadpoolctl import threadpool_limits

from coefpack.panel import forces, geometry, kernels
from coefpack.panel.solver import OnsetFlow, Solver, check_wakes, factorize

ROOT = Path(__file__).resolve().parents[1]
DEMO_CSV = ROOT / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv"
N_CHORD, N_SPAN = 10, 100
AWA_DEG = 8.0
JIB_WINDWARD_M = 0.5
REPEAT = 3                      # quick mode; --full sets FULL_REPEAT
FULL_REPEAT = 7
N_DGEMM = 2000
sys.path.insert(0, str(Path(__file__).resolve().parent))
from table import before_checkout  # noqa: E402  (bench/table.py)

#: The "before" checkout ($COEFPACK_BENCH_BEFORE, bench/table.py), or None.
BEFORE = before_checkout()


def bench_sections() -> geometry.Sections:
    """The demo planform, flat and untwisted, jib moved to windward (see the module docstring)."""
    sec = geometry.read_sections_csv(DEMO_CSV)
    out = []
    for s in sec.surfaces:
        d = np.tile([-1.0, 0.0, 0.0], (len(s.chord_m), 1))
        le = s.le_m + ([0.0, -JIB_WINDWARD_M, 0.0] if s.name == "jib" else 0.0)
        out.append(replace(s, le_m=le, direction=d, camber=np.zeros_like(s.camber)))
    return replace(sec, surfaces=tuple(out))


def spread(values) -> dict:
    """``{"min", "median", "max"}`` of a list of figures."""
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def _timed(fn, repeat=None):
    """``(spread of the wall-clock seconds, the last value)`` of ``repeat`` runs of ``fn``."""
    times, value = [], None
    for _ in range(REPEAT if repeat is None else repeat):
        t0 = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - t0)
    return spread(times), value


def load_average() -> list:
    """The 1-, 5- and 15-minute load averages (what else the shared machine was doing)."""
    return [round(x, 2) for x in os.getloadavg()]


def dgemm_figures(n: int = N_DGEMM) -> dict:
    """GFLOP/s of an ``n x n`` matrix product (``2 n^3`` flops, median run), one BLAS thread and default."""
    a = np.random.default_rng(0).standard_normal((n, n))
    out = {"n": n}
    for name, limit in (("one_thread", 1), ("default_threads", None)):
        with threadpool_limits(limits=limit, user_api="blas"):
            s, _ = _timed(lambda: a @ a)
        out[f"{name}_gflops"] = 2.0 * n ** 3 / s["median"] / 1e9
    return out


def coefpack_cold(sections):
    """One cold case from sections to forces; returns ``(solver, result)``."""
    lattice = geometry.build_lattice(sections, N_CHORD, N_SPAN)
    s = Solver(lattice, OnsetFlow(awa_deg=0.0))
    return s, forces.evaluate(s, OnsetFlow(awa_deg=AWA_DEG))


def lu_seconds(aic, factor, repeat=None) -> dict:
    """Spread of in-place factorizations of fresh copies of ``aic`` (the copy is not timed)."""
    times = []
    for _ in range(REPEAT if repeat is None else repeat):
        a = aic.copy()
        t0 = time.perf_counter()
        factor(a)
        times.append(time.perf_counter() - t0)
    return spread(times)


def stage_seconds(sections, solver) -> dict:
    """The cold case stage by stage (see the module docstring), each a spread."""
    lat = solver.lattice
    wake, flow = OnsetFlow(awa_deg=0.0), OnsetFlow(awa_deg=AWA_DEG)

    def fresh_forces():
        s = Solver(lat, wake, check_wake=False)
        t0 = time.perf_counter()
        forces.evaluate(s, flow)
        return time.perf_counter() - t0

    assembly, aic = _timed(lambda: solver.normal_influence(lat.collocation_m, lat.normal))
    return {"lattice": _timed(lambda: geometry.build_lattice(sections, N_CHORD, N_SPAN))[0],
            "wake_checks": _timed(lambda: check_wakes(lat, solver.leg_dir))[0],
            "assembly": assembly, "lu": lu_seconds(aic, factorize),
            "forces": spread([fresh_forces() for _ in range(REPEAT)])}, aic


def coefpack_figures(sections) -> dict:
    cold_s, (solver, result) = _timed(lambda: coefpack_cold(sections))
    # Onsets 2, 3, 4.. on the same lattice: direct forces, then the kept bound-filament matrix.
    other = OnsetFlow(awa_deg=AWA_DEG + 1.0)
    warm_first_s, _ = _timed(lambda: forces.evaluate(solver, other), repeat=1)
    warm_matrix_s, _ = _timed(lambda: forces.evaluate(solver, other), repeat=1)
    warm_s, warm = _timed(lambda: forces.evaluate(solver, other))
    stages, aic = stage_seconds(sections, solver)
    lu_s = stages["lu"]["median"]
    with threadpool_limits(limits=None, user_api="blas"):
        lu_threads_s = lu_seconds(aic, lambda a: la.lu_factor(a.T, overwrite_a=True, check_finite=False))
    solve_s, _ = _timed(lambda: solver.circulation(other), repeat=10)
    n = solver.lattice.n_panels
    flops = 2.0 * n ** 3 / 3.0
    dgemm = dgemm_figures()
    return {
        "n_panels": n, "cold_s": cold_s, "ratio_to_lu": cold_s["median"] / lu_s,
        "breakdown_s": {**stages, "total": sum(v["median"] for v in stages.values())},
        "warm_first_s": warm_first_s["median"], "warm_matrix_s": warm_matrix_s["median"],
        "warm_s": warm_s, "back_substitution_s": solve_s,
        "lu": {"flops": flops, "one_thread_s": lu_s, "one_thread_gflops": flops / lu_s / 1e9,
               "default_threads_s": lu_threads_s["median"],
               "default_threads_gflops": flops / lu_threads_s["median"] / 1e9,
               "fraction_of_dgemm_one_thread": flops / lu_s / 1e9 / dgemm["one_thread_gflops"]},
        "dgemm": dgemm, "cl": result.cl, "cdi": result.cdi, "cl_warm": warm.cl,
    }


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
    """``VortexLatticeMethod.run()`` right after a coefpack cold case, ``REPEAT`` pairs, so that
    both see the same load of the shared machine; the ratio is taken pair by pair."""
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

    ours, theirs = [], []
    for _ in range(REPEAT):
        ours.append(_timed(lambda: coefpack_cold(sections), repeat=1)[0]["median"])
        run_s, (vlm, out) = _timed(one, repeat=1)
        theirs.append(run_s["median"])
    return {"version": asb.__version__, "n_panels": int(len(vlm.vortex_strengths)),
            "run_s": spread(theirs), "coefpack_cold_s": spread(ours),
            "ratio": spread([a / b for a, b in zip(theirs, ours)]),
            "cl": float(out["CL"]), "cdi_nearfield": float(out["CD"])}


def cold_row_figures(sections) -> dict:
    """The cold case, the one-thread LU of its matrix and the cold case of the checkout ``BEFORE``
    (a subprocess), alternated ``REPEAT`` times: the issue-19 row's now, anchor and before."""
    solver, _ = coefpack_cold(sections)
    aic = solver.normal_influence(solver.lattice.collocation_m, solver.lattice.normal)
    now, lu, before = [], [], []
    for _ in range(REPEAT):
        now.append(_timed(lambda: coefpack_cold(sections), repeat=1)[0]["median"])
        lu.append(lu_seconds(aic, factorize, repeat=1)["median"])
        if before_python():
            before.append(before_cold_s())
    return {"now_s": spread(now), "lu_s": spread(lu), "before_s": spread(before) if before else None,
            "ratio_to_lu": spread([a / b for a, b in zip(now, lu)])}


# The cold case in the checkout BEFORE with its own interpreter: one warm-up (imports, caches),
# then one timed run, as this process times its own.
BEFORE_COLD = """import json, sys, time
sys.path.insert(0, "bench")
import bench_panel as bp
sections = bp.bench_sections()
bp.coefpack_cold(sections)
t0 = time.perf_counter()
bp.coefpack_cold(sections)
print(json.dumps(time.perf_counter() - t0))
"""


def before_python():
    """The interpreter of the checkout ``BEFORE`` (main's code, untouched until a merge), or None."""
    return BEFORE / ".venv" / "bin" / "python" if BEFORE else None


def before_cold_s() -> float:
    out = subprocess.run([str(before_python()), "-c", BEFORE_COLD], cwd=BEFORE, check=True,
                         capture_output=True, text=True).stdout
    return float(json.loads(out.splitlines()[-1]))


NUMBA_STARTUP = """import time
t0 = time.process_time()
from coefpack.panel import kernels
kernel = kernels.kernel_for(0, "numba")
t1 = time.process_time()
from coefpack.panel import geometry, mesh
from coefpack.panel.solver import OnsetFlow, Solver
lattice = geometry.build_lattice(mesh.read_sections(%r), 2, 3)
t2 = time.process_time()
Solver(lattice, OnsetFlow(awa_deg=25.0), 0.0, kernel="numba")
t3 = time.process_time()
Solver(lattice, OnsetFlow(awa_deg=25.0), 0.0, kernel="numpy")
print(kernel.name, t1 - t0, (t3 - t2) - (time.process_time() - t3))
""" % str(DEMO_CSV)


def numba_figures(sections) -> dict:
    """numba's start-up in fresh interpreters (CPU s: import, first call less a numpy one) and,
    in this process (start-up paid), the cold case on numpy's kernels beside the table's."""
    runs = [subprocess.run([sys.executable, "-c", NUMBA_STARTUP], cwd=ROOT, check=True, capture_output=True,
                           text=True).stdout.split() for _ in range(REPEAT)]
    if runs[0][0] != "numba":
        return {"skipped": "numba is not installed"}

    def cold_numpy():
        lattice = geometry.build_lattice(sections, N_CHORD, N_SPAN)
        return forces.evaluate(Solver(lattice, OnsetFlow(awa_deg=0.0), kernel="numpy"),
                               OnsetFlow(awa_deg=AWA_DEG))

    numpy_s, ref = _timed(cold_numpy)
    table_s, fast = _timed(lambda: coefpack_cold(sections))
    return {"import_cpu_s": spread([float(r[1]) for r in runs]),
            "first_call_cpu_s": spread([float(r[2]) for r in runs]),
            "thresholds_panels": {"fresh": kernels.NUMBA_MIN_PANELS_FRESH,
                                  "loaded": kernels.NUMBA_MIN_PANELS_LOADED},
            "cold_numpy_s": numpy_s, "cold_table_s": table_s, "kernel_at_2000": fast[0].kernel.name,
            "same_bits": bool(np.array_equal(ref.gamma, fast[1].gamma) and ref.cl == fast[1].cl
                              and ref.cdi == fast[1].cdi and np.array_equal(ref.force_n, fast[1].force_n))}


def cli_figures() -> dict:
    """``coefpack panel`` end to end beside a Python that imports numpy, alternated."""
    args = ["-m", "coefpack.pipeline.cli", "panel", str(DEMO_CSV.relative_to(ROOT)), "--awa-deg", "25"]
    runs = {"now": ([sys.executable, *args], ROOT), "anchor": ([sys.executable, "-c", "import numpy"], ROOT)}
    if before_python():
        runs["before"] = ([str(before_python()), *args], BEFORE)
    wall, cpu = {k: [] for k in runs}, {k: [] for k in runs}
    for _ in range(REPEAT):
        for name, (cmd, cwd) in runs.items():
            t0, c0 = time.perf_counter(), os.times()
            subprocess.run(cmd, check=True, capture_output=True, cwd=cwd)
            c1 = os.times()
            wall[name].append(time.perf_counter() - t0)
            cpu[name].append(c1.children_user - c0.children_user + c1.children_system - c0.children_system)
    return {"command": "coefpack panel raw_data/nacra17-demo/geometry/sailplan.csv --awa-deg 25",
            "seconds": spread(wall["now"]), "cpu_s": spread(cpu["now"]),
            "anchor": "python -c 'import numpy'", "anchor_s": spread(wall["anchor"]),
            "anchor_cpu_s": spread(cpu["anchor"]),
            "before_s": spread(wall["before"]) if "before" in wall else None,
            "before_cpu_s": spread(cpu["before"]) if "before" in cpu else None,
            "ratio": spread([a / b for a, b in zip(wall["now"], wall["anchor"])])}


def twist_sweep_figures() -> dict:
    """The demo rig's twist-rate sweep: 5 twists, each trimmed to cl = 1.5, 10 x 40 lattice, image plane."""
    sec = geometry.read_sections_csv(DEMO_CSV)
    twist = np.linspace(0.0, 20.0, 5)

    def sweep():
        out = [forces.run_case(geometry.twisted(sec, t), OnsetFlow(awa_deg=25.0), mirror_z_m=0.0,
                               n_chord=10, n_span=40, cl_target=1.5) for t in twist]
        return [c.result for c in out], sum(c.factorizations for c in out)

    sweep_s, (results, n_fact) = _timed(sweep, repeat=1)
    cdi = np.array([r.cdi for r in results])
    vce = np.array([r.z_ce_m for r in results]) / 9.86
    return {"twist_deg": twist.tolist(), "seconds": sweep_s["median"], "factorizations": n_fact,
            "dcdi_dtwist_per_deg": float(np.polyfit(twist, cdi, 1)[0]),
            "dvce_dtwist_per_deg": float(np.polyfit(twist, vce, 1)[0])}


def _row(row, unit, now, anchor, before, goal, met, load) -> dict:
    """One row of the ``issue19`` list (the shape of docs/benchmarks.md)."""
    def shape(fig, **extra):
        return None if fig is None else {"min": fig["min"], "median": fig["median"], "max": fig["max"],
                                         **extra}
    return {"row": row, "unit": unit, "now": shape(now, repeats=REPEAT), "anchor": anchor,
            "before": shape(before), "goal": goal, "met": bool(met), "load_average": load}


def issue19_rows(cold, theirs, cli, loads) -> list:
    """The lattice rows of issue 19: the cold case against the one-thread LU, AeroSandbox pair
    by pair, and the command line against a Python that imports numpy."""
    ratio_lu = cold["ratio_to_lu"]["median"]
    rows = [_row("lattice, main + jib, 2,000 panels, cold (geometry to forces)", "s", cold["now_s"],
                 {"name": "dense LU of n = 2,000, one BLAS thread", **cold["lu_s"]}, cold["before_s"],
                 "<= 0.2 s and <= 2x the one-thread LU", cold["now_s"]["median"] <= 0.2 and ratio_lu <= 2.0,
                 loads["cold"])]
    rows[0]["ratio_to_anchor"] = cold["ratio_to_lu"]
    if "run_s" in theirs:
        row = _row("lattice against AeroSandbox VortexLatticeMethod.run(), pair by pair", "s",
                   theirs["coefpack_cold_s"], {"name": f"AeroSandbox {theirs['version']}", **theirs["run_s"]},
                   None, ">= 8x AeroSandbox", theirs["ratio"]["median"] >= 8.0, loads["asb"])
        row["ratio_to_anchor"] = theirs["ratio"]
        rows.append(row)
    rows.append(_row("coefpack panel SAILPLAN --awa-deg 25, whole process", "s", cli["seconds"],
                     {"name": "python -c 'import numpy'", **cli["anchor_s"]}, cli["before_s"], "<= 0.4 s",
                     cli["seconds"]["median"] <= 0.4, loads["cli"]))
    return rows


def run(full: bool = False) -> dict:
    global REPEAT
    REPEAT = FULL_REPEAT if full else REPEAT
    before = load_average()
    sections = bench_sections()
    kernels.kernel_for(0, "numba")        # numba's start-up paid here, as in any long-lived process
    numba = numba_figures(sections)
    ours = coefpack_figures(sections)
    loads = {"cold": load_average()}
    cold = cold_row_figures(sections)
    loads["asb"] = load_average()
    theirs = aerosandbox_figures(sections)
    loads["cli"] = load_average()
    cli = cli_figures()
    out = {"lattice": {"n_chord": N_CHORD, "n_span": N_SPAN, "surfaces": ["main", "jib"],
                       "awa_deg": AWA_DEG, "image_plane": None},
           "coefpack": ours, "cold_row": cold, "aerosandbox": theirs, "cli": cli, "numba": numba,
           "twist_sweep": twist_sweep_figures(), "repeats": REPEAT}
    if "run_s" in theirs:
        out["speedup_cold"] = theirs["ratio"]
        out["speedup_warm"] = theirs["run_s"]["median"] / ours["warm_s"]["median"]
        out["cl_relative_difference"] = ours["cl"] / theirs["cl"] - 1.0
    out["issue19"] = issue19_rows(cold, theirs, cli, loads)
    out["load_average"] = {"before": before, "after": load_average()}
    return out


if __name__ == "__main__":
    print(json.dumps(run(full="--full" in sys.argv[1:]), indent=1, sort_keys=True))
