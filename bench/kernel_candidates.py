"""Candidates for fusing the lattice's elementwise passes, measured on one cache-sized block.

    .venv/bin/python bench/kernel_candidates.py     (prints JSON; nothing is written)

Issue 19 item 1 asks to fuse the elementwise passes of the influence and force
kernels with numba, numexpr or blocked numpy, measuring each. The work that
dominates both (``coefpack.panel.influence._factors``: about 60 % of the
assembly's and 80 % of the first force evaluation's CPU time) is the node
distances ``|p - q|`` and the finite-filament factor ``2 pi F`` (module doc of
``influence``). Each candidate computes exactly that on the block size the
solver uses (``BLOCK_ENTRIES`` point-node pairs, demo rig at 10 x 100):

* ``numpy``: the solver's kernels as they are (cache-blocked passes);
* ``numexpr``: one fused expression each for the distances and the factor,
  one numexpr thread (the solver's own threads already split the blocks);
* ``numba``: one fused loop (``njit``, no fastmath, so the same IEEE operations);
* ``scipy_cdist``: the distances only, ``scipy.spatial.distance.cdist``.

Per candidate: CPU milliseconds per block (``time.process_time``, median of
``ROUNDS`` rounds of ``CALLS`` calls), the largest relative difference from
numpy, and the seconds its import adds to a fresh interpreter that already has
numpy and scipy.linalg (the panel command's floor), median of ``IMPORTS``
subprocesses; numba also gives its first-call compile time. A candidate that is
not installed (numexpr and numba are no dependency of coefpack) is reported as
skipped: ``.venv/bin/pip install numexpr==2.14.2 numba==0.68.0`` to measure them.
"""

from __future__ import annotations

import json
import math
import statistics
import subprocess
import sys
import time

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


def numba_kernel():
    import numba

    on_filament = influence.ON_FILAMENT

    @numba.njit(fastmath=False)
    def run(p, q, len2, reg2):
        nc, ns = q.shape[0], q.shape[1]
        n = np.empty((nc, ns))
        out = np.empty((p.shape[0], nc - 1, ns - 1))
        for a in range(p.shape[0]):
            for i in range(nc):
                for j in range(ns):
                    dx, dy, dz = p[a, 0] - q[i, j, 0], p[a, 1] - q[i, j, 1], p[a, 2] - q[i, j, 2]
                    n[i, j] = math.sqrt(dx * dx + dy * dy + dz * dz)
            for i in range(nc - 1):
                for j in range(ns - 1):
                    n1, n2 = n[i, j], n[i, j + 1]
                    f = n1 + n2
                    t = (f * f - len2[i, j]) * (n1 * n2)
                    out[a, i, j] = 0.0 if t < on_filament * reg2[i, j] else f / (t + reg2[i, j])
        return out

    return run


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
    "numba": (numba_kernel, "numba", "factor"),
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
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=1, sort_keys=True))
