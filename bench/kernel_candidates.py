"""Candidates for fusing the lattice's elementwise passes, measured on one cache-sized block.

    .venv/bin/python bench/kernel_candidates.py     (prints JSON; nothing is written)

Issue 19 item 1 asks to fuse the elementwise passes of the influence and force
kernels with numba, numexpr or blocked numpy, measuring each. The work that
dominates both is ``coefpack.panel.influence.factors`` (about 60 % of the
assembly's CPU time and 80 % of the first force evaluation's): the node
distances ``|p - q|``, the finite-filament factors ``2 pi F`` and the legs'
factors (module doc of ``influence``). On the block size the solver uses
(``BLOCK_ENTRIES`` point-node pairs, demo rig at 10 x 100):

* ``numpy``: the solver's kernels as they are (cache-blocked passes);
* ``numexpr``: one fused expression each for the distances and the spanwise
  factor, one numexpr thread (the solver's own threads already split the blocks);
* ``numba``: all of ``factors`` as one loop per point (``njit``, no fastmath,
  the same IEEE operations in the same order: ``coefpack.panel.fused``), on the
  block and in the bench's whole cold case on ``Solver(kernel="numba")``,
  alternated with ``kernel="numpy"``;
* ``scipy_cdist``: the distances only, ``scipy.spatial.distance.cdist``.

Per candidate: CPU milliseconds per block (``time.process_time``, median of
``ROUNDS`` rounds of ``CALLS`` calls), whether it agrees with numpy, and the
seconds its import adds to a fresh interpreter that already has numpy and
scipy.linalg (the panel command's floor), median of ``IMPORTS`` subprocesses,
and its first call (numba compiles there). A candidate that is not installed
is reported as skipped (numexpr is no dependency of coefpack:
``.venv/bin/pip install numexpr==2.14.2`` to measure it). The numba candidate is
the kernel coefpack ships since this measurement chose it (``panel/fused.py``,
numba pinned in requirements.lock); the others are used by nothing.
"""

from __future__ import annotations

import json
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
    """One block of points against one surface's nodes, as ``Solver`` feeds ``factors``."""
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
    """The shipped numba kernel (``coefpack.panel.fused.factors``: ``influence.factors`` as one
    loop per point, the same IEEE operations in the same order, so the same bits)."""
    from coefpack.panel import fused

    return fused.factors


def cold_case_seconds(factors) -> dict:
    """The bench's cold case (``bench_panel``'s lattice) on the numpy and the numba kernels
    (``Solver(kernel=...)``), alternated ``ROUNDS`` times; medians, and whether they agree."""
    del factors          # the solver takes the kernel by name
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_panel
    from coefpack.panel import forces, geometry
    from coefpack.panel.solver import OnsetFlow, Solver

    sections = bench_panel.bench_sections()
    times, results = {"numpy": [], "numba": []}, {}
    for _ in range(ROUNDS):
        for name in times:
            t0 = time.perf_counter()
            lattice = geometry.build_lattice(sections, bench_panel.N_CHORD, bench_panel.N_SPAN)
            solver = Solver(lattice, OnsetFlow(awa_deg=0.0), kernel=name)
            results[name] = forces.evaluate(solver, OnsetFlow(awa_deg=bench_panel.AWA_DEG))
            times[name].append(time.perf_counter() - t0)
    a, b = results["numpy"], results["numba"]
    return {"numpy_s": statistics.median(times["numpy"]), "candidate_s": statistics.median(times["numba"]),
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
    """The whole ``factors`` (distances, both filament families, legs) on the block, and a cold case."""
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
    ref = influence.factors(p, system, core_m, True)
    return {"factors_cpu_ms": cpu_ms(lambda *_: factors(p, system, core_m, True), args),
            "numpy_factors_cpu_ms": cpu_ms(lambda *_: influence.factors(p, system, core_m, True), args),
            "same_bits": all(np.array_equal(a, b) for a, b in zip(ref, value)),
            "first_call_s": first_s, "import_s": import_s("numba"), "cold_case": cold_case_seconds(factors)}


if __name__ == "__main__":
    print(json.dumps(run(), indent=1, sort_keys=True))
