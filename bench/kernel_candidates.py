"""Candidates for fusing the lattice's elementwise passes, measured on one cache-sized block.

    .venv/bin/python bench/kernel_candidates.py     (prints JSON; nothing is written)

Issue 19 item 1 asks to fuse the elementwise passes of the influence and force
kernels with numba, numexpr or blocked numpy, measuring each. The work that
dominates both is ``coefpack.panel.influence._factors`` (about 60 % of the
assembly's CPU time and 80 % of the first force evaluation's): the node
distances ``|p - q|``, the finite-filament factors ``2 pi F`` and the legs'
factors (module doc of ``influence``). On the block size the solver uses
(``BLOCK_ENTRIES`` point-node pairs, demo rig at 10 x 100):

* ``numpy``: the solver's kernels as they are (cache-blocked passes);
* ``numexpr``: one fused expression each for the distances and the spanwise
  factor, one numexpr thread (the solver's own threads already split the blocks);
* ``numba``: all of ``_factors`` as one loop per point (``njit``, no fastmath,
  the same IEEE operations in the same order), on the block and in the bench's
  whole cold case (``bench_panel.coefpack_cold``) with ``_factors`` replaced,
  alternated with the solver as it is;
* ``scipy_cdist``: the distances only, ``scipy.spatial.distance.cdist``.

Per candidate: CPU milliseconds per block (``time.process_time``, median of
``ROUNDS`` rounds of ``CALLS`` calls), whether it agrees with numpy, and the
seconds its import adds to a fresh interpreter that already has numpy and
scipy.linalg (the panel command's floor), median of ``IMPORTS`` subprocesses,
and its first call (numba compiles there). A candidate that is not installed
(numexpr and numba are no dependency of coefpack) is reported as skipped:
``.venv/bin/pip install numexpr==2.14.2 numba==0.68.0`` to measure them, and
uninstall them after. Nothing here is used by coefpack itself.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
import time

from pathlib import Path

import numpy as np

from coefpack.panel import influence

N_CHORD, N_SPAN = 10, 100
ROUNDS, CALLS, IMPORTS = 5, 100, 5


def block():
    """One block of points against one surface's nodes, as ``Solver`` feeds ``_factors``."""
    rng = np.random.default_rng(0)
    q = rng.standard_normal((N_CHORD + 1, N_SPAN + 1, 3))
    m = max(1, influence.BLOCK_ENTRIES // (2 * q.shape[0] * q.shape[1]))
    len2 = rng.random((N_CHORD, N_SPAN))
    return rng.standard_normal((m, 3)), q, len2, 2e-14 * len2


def numpy_kernel(p, q, len2, reg2):
    n = influence._node_distances(p, q)
    return influence._factor(n[:, :-1, :-1], n[:, :-1, 1:], len2, reg2, True)


def numexpr_kernel():
    import numexpr as ne

    ne.set_num_threads(1)

    def run(p, q, len2, reg2):
        px, py, pz = (p[:, k, None, None] for k in range(3))
        qx, qy, qz = (q[None, :, :, k] for k in range(3))
        n = ne.evaluate("sqrt((px - qx)**2 + (py - qy)**2 + (pz - qz)**2)")
        n1, n2, lim = n[:, :-1, :-1], n[:, :-1, 1:], influence.ON_FILAMENT * reg2
        return ne.evaluate("where((n1 * n2) * ((n1 + n2) * (n1 + n2) - len2) < lim, 0.0, "
                           "(n1 + n2) / ((n1 * n2) * ((n1 + n2) * (n1 + n2) - len2) + reg2))")

    return run


def numba_factors():
    """``influence._factors`` as one numba loop per point (the same IEEE operations in the same
    order, so the same bits), for the block and for a whole cold case."""
    import numba

    @numba.njit(fastmath=False, nogil=True)
    def filament(n1, n2, length2, c2, zero_on, on_filament):
        reg, f = c2 * max(length2, 1e-300), n1 + n2
        t = (f * f - length2) * (n1 * n2)
        return 0.0 if zero_on and t < on_filament * reg else f / (t + reg)

    @numba.njit(fastmath=False, nogil=True)
    def loop(p, q, d, len2_s, len2_c, c2, core2, zero_on, on_filament):
        nc1, ns1 = q.shape[0], q.shape[1]
        f_s, f_c = np.empty((len(p), nc1 - 1, ns1 - 1)), np.empty((len(p), nc1 - 1, ns1))
        f_l, n = np.empty((len(p), ns1)), np.empty((nc1, ns1))
        for a in range(len(p)):
            for i in range(nc1):
                for j in range(ns1):
                    dx, dy, dz = p[a, 0] - q[i, j, 0], p[a, 1] - q[i, j, 1], p[a, 2] - q[i, j, 2]
                    n[i, j] = math.sqrt(dx * dx + dy * dy + dz * dz)
            for i in range(nc1 - 1):
                for j in range(ns1 - 1):
                    f_s[a, i, j] = filament(n[i, j], n[i, j + 1], len2_s[i, j], c2, zero_on, on_filament)
                for j in range(ns1):
                    f_c[a, i, j] = filament(n[i, j], n[i + 1, j], len2_c[i, j], c2, zero_on, on_filament)
            for k in range(ns1):
                dr = ((p[a, 0] - q[nc1 - 1, k, 0]) * d[k, 0] + (p[a, 1] - q[nc1 - 1, k, 1]) * d[k, 1]
                      + (p[a, 2] - q[nc1 - 1, k, 2]) * d[k, 2])
                f_l[a, k] = 1.0 / ((n[nc1 - 1, k] - dr) * n[nc1 - 1, k] + core2)
        return f_s, f_c, f_l

    def factors(points_m, system, core_m, zero_on_filament):
        if zero_on_filament:   # the same bounding-box test as influence._factors
            lo, hi = system.q_m.min(axis=(0, 1)) - core_m, system.q_m.max(axis=(0, 1)) + core_m
            zero_on_filament = bool(np.any(np.all((points_m >= lo) & (points_m <= hi), axis=1)))
        return loop(np.ascontiguousarray(points_m), system.q_m, system.d, system.len2_s, system.len2_c,
                    2.0 * core_m * core_m, core_m * core_m, zero_on_filament, influence.ON_FILAMENT)

    return factors


def cold_case_seconds(factors) -> dict:
    """The bench's cold case (``bench_panel.coefpack_cold``) with ``influence._factors`` as it is
    and replaced by ``factors``, alternated ``ROUNDS`` times; medians, and whether they agree."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_panel

    sections, numpy_factors = bench_panel.bench_sections(), influence._factors
    times, results = {"numpy": [], "candidate": []}, {}
    try:
        for _ in range(ROUNDS):
            for name, fn in (("numpy", numpy_factors), ("candidate", factors)):
                influence._factors = fn
                t0 = time.perf_counter()
                results[name] = bench_panel.coefpack_cold(sections)[1]
                times[name].append(time.perf_counter() - t0)
    finally:
        influence._factors = numpy_factors
    a, b = results["numpy"], results["candidate"]
    return {"numpy_s": statistics.median(times["numpy"]), "candidate_s": statistics.median(times["candidate"]),
            "same_cl_cdi_gamma": bool(a.cl == b.cl and a.cdi == b.cdi and np.array_equal(a.gamma, b.gamma))}


def cdist_kernel():
    from scipy.spatial.distance import cdist

    return lambda p, q, len2, reg2: cdist(p, q.reshape(-1, 3)).reshape(len(p), *q.shape[:2])


def cpu_ms(fn, args) -> float:
    rounds = []
    for _ in range(ROUNDS):
        t0 = time.process_time()
        for _ in range(CALLS):
            fn(*args)
        rounds.append((time.process_time() - t0) / CALLS * 1e3)
    return statistics.median(rounds)


def import_s(module: str) -> float:
    """Median seconds ``import module`` adds after numpy and scipy.linalg, in fresh interpreters."""
    code = ("import time, numpy, scipy.linalg\nt = time.perf_counter()\n"
            f"import {module}\nprint(time.perf_counter() - t)")
    return statistics.median(float(subprocess.run([sys.executable, "-c", code], capture_output=True,
                                                  text=True, check=True).stdout)
                             for _ in range(IMPORTS))


# name -> (factory of the kernel, module its import costs, what it computes)
CANDIDATES = {
    "numexpr": (numexpr_kernel, "numexpr", "factor"),
    "scipy_cdist": (cdist_kernel, "scipy.spatial.distance", "distances"),
}


def run() -> dict:
    p, q, len2, reg2 = block()
    args = (p, q, len2, reg2)
    ref = {"factor": numpy_kernel(*args), "distances": influence._node_distances(p, q)}
    out = {"block_points": len(p), "block_nodes": q.shape[0] * q.shape[1],
           "numpy": {"factor_cpu_ms": cpu_ms(numpy_kernel, args),
                     "distances_cpu_ms": cpu_ms(lambda p, q, *_: influence._node_distances(p, q), args)}}
    for name, (factory, module, what) in CANDIDATES.items():
        try:
            t0 = time.perf_counter()
            kernel = factory()
            value = kernel(*args)                      # numba compiles here
            first_s = time.perf_counter() - t0
        except ImportError as exc:
            out[name] = {"skipped": str(exc)}
            continue
        scale = np.maximum(np.abs(ref[what]), np.finfo(float).tiny)
        out[name] = {f"{what}_cpu_ms": cpu_ms(kernel, args), "first_call_s": first_s,
                     "max_relative_difference": float(np.max(np.abs(value - ref[what]) / scale)),
                     "import_s": import_s(module)}
    out["numba"] = numba_figures(args)
    return out


def numba_figures(args) -> dict:
    """The whole ``_factors`` (distances, both filament families, legs) on the block, and a cold case."""
    p, q, len2, _ = args
    system = influence.make_system(q, np.tile([-1.0, 0.0, 0.0], (q.shape[1], 1)), 1.0, 0, np.zeros(3))
    core_m = 1e-7
    try:
        t0 = time.perf_counter()
        factors = numba_factors()
        value = factors(p, system, core_m, True)                   # compiles here
        first_s = time.perf_counter() - t0
    except ImportError as exc:
        return {"skipped": str(exc)}
    ref = influence._factors(p, system, core_m, True)
    return {"factors_cpu_ms": cpu_ms(lambda *_: factors(p, system, core_m, True), args),
            "numpy_factors_cpu_ms": cpu_ms(lambda *_: influence._factors(p, system, core_m, True), args),
            "same_bits": all(np.array_equal(a, b) for a, b in zip(ref, value)),
            "first_call_s": first_s, "import_s": import_s("numba"), "cold_case": cold_case_seconds(factors)}


if __name__ == "__main__":
    print(json.dumps(run(), indent=1, sort_keys=True))
