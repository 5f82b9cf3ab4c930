"""Evaluation speed of the sweep surfaces in the numpy-only reader: the issue-19 rows of ``bench_sweeps.run()``.

Every row is timed in child processes, this code's interpreter ("now") and
the checkout named by ``COEFPACK_BENCH_BEFORE`` ("before", bench/table.py), alternating repeat by repeat so both see the same
load. A child loads the stored surface documents, makes one untimed call on
4,096 points (it builds what a reader builds once, e.g. the hull's cell
tree) and times one call on all points. Points are random convex
combinations of three data points (inside the data's hull). The anchor of the
grid rows, "a tensor-product cubic B-spline in numpy", is the term-by-term
evaluation ``numerics.TensorBSpline.evaluate`` (in blocks, as main's reader
calls it) of the interpolating spline of the same grid, timed in the same
children.

``tensor_forms`` are in-process figures of the cell-by-cell contraction
(``pipeline/pack/models/surface_tensor.py``) for d = 2, 3, 5 inputs, degree 1
and 3, six outputs, beside the term-by-term evaluation, with the flops per
point, and ``numpy_rates`` what numpy reaches per element and per matrix
product on the machine. Run alone: ``python bench/surface_eval.py SPEC`` is
the child.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

WARM_POINTS = 4096
GOAL_GRID, GOAL_SCATTERED = 1e6, 2e5


def _inside_points(X: np.ndarray, n: int, seed: int = 2) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, X.shape[0], size=(n, 3))
    return np.einsum("nk,nkd->nd", rng.dirichlet(np.ones(3), size=n), X[pick])


# --------------------------------------------------------------------------- child
def _terms(spline, P, *, gradient: bool) -> list:
    """The term-by-term evaluation in blocks of 2^21 gathered floats (main's reader's blocks): one call on
    every point would gather (points, terms, outputs) at once and spend its time in memory."""
    step = max(1, (1 << 21) // (int(np.prod([k + 1 for k in spline.degrees])) * spline.n_outputs))
    return [spline.evaluate(P[s:s + step], gradient=gradient) for s in range(0, len(P), step)]


def _calls(surf, spline, P):
    """Call name -> function of the points, for one surface document."""
    kw = lambda Q: {c: Q[:, i] for i, c in enumerate(surf.inputs)}  # noqa: E731
    calls = {"predict": lambda Q: surf.predict(**kw(Q)), "jacobian": lambda Q: surf.jacobian(**kw(Q)),
             "validity": lambda Q: surf.validity.outside(Q)}
    if spline is not None:
        calls["terms_values"] = lambda Q: _terms(spline, Q, gradient=False)
        calls["terms_jacobian"] = lambda Q: _terms(spline, Q, gradient=True)
    return calls


def child(spec_path: str) -> dict:
    """Seconds of every (row, call) of the spec, with this interpreter's coefpack."""
    from coefpack.pipeline.pack import numerics
    from coefpack.pipeline.pack.models.surface import ResponseSurface

    spec = json.loads(Path(spec_path).read_text())
    out = {}
    for job in spec["jobs"]:
        doc = json.loads(Path(job["doc"]).read_text())
        surf = ResponseSurface.from_dict(doc)
        spline = next((numerics.TensorBSpline.from_dict(p["spline"]) for p in doc["parts"]
                       if p["form"] == "tensor_spline"), None)
        P = np.load(job["points"])
        calls = _calls(surf, spline, P)
        for name in job["calls"]:
            calls[name](P[:WARM_POINTS])
            t0 = time.perf_counter()
            calls[name](P)
            out[f"{job['key']}/{name}"] = time.perf_counter() - t0
    return out


def _run_child(python: str, spec: Path) -> dict:
    done = subprocess.run([python, __file__, str(spec)], capture_output=True, text=True,
                          cwd="/")  # never the checkout: the interpreter's own coefpack is measured
    if done.returncode:
        raise RuntimeError(f"{python} {__file__}: {done.stderr.strip().splitlines()[-1:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------------------- rows
def _stats(values):
    return {"min": min(values), "median": statistics.median(values), "max": max(values), "repeats": len(values)}


def _rate(n: int, seconds):
    return None if seconds is None else _stats([n / s for s in seconds])


# The anchor of the grid rows: the term-by-term evaluation of the grid's interpolating spline
# (the ``spline`` job: the same grid fitted with ``model = "spline"``).
VALUES_ANCHOR, JACOBIAN_ANCHOR = "spline/terms_values", "spline/terms_jacobian"
ROWS = (  # job key, call, row, goal, anchor ("job/call")
    ("grid", "predict", "surface eval, 2,250-point full grid, chosen surface, values", GOAL_GRID, VALUES_ANCHOR),
    ("grid", "jacobian", "surface eval, 2,250-point full grid, chosen surface, Jacobian", GOAL_GRID, JACOBIAN_ANCHOR),
    ("spline", "predict", "surface eval, 2,250-point full grid, tensor_spline form, values", GOAL_GRID, VALUES_ANCHOR),
    ("spline", "jacobian", "surface eval, 2,250-point full grid, tensor_spline form, Jacobian", GOAL_GRID,
     JACOBIAN_ANCHOR),
    ("scattered", "predict", "surface eval, 2,250 scattered points, chosen surface, values", GOAL_SCATTERED, None),
    ("scattered", "jacobian", "surface eval, 2,250 scattered points, chosen surface, Jacobian", GOAL_SCATTERED, None),
    ("scattered", "validity", "validity alone, 2,250 scattered points (5-D hull)", GOAL_SCATTERED, None),
    ("s20000", "predict", "surface eval, 20,000 scattered points (pu_rbf), values", GOAL_SCATTERED, None),
    ("s20000", "jacobian", "surface eval, 20,000 scattered points (pu_rbf), Jacobian", GOAL_SCATTERED, None),
    ("s20000", "validity", "validity alone, 20,000 scattered points (5-D hull)", GOAL_SCATTERED, None),
)
ANCHOR = "a tensor-product cubic B-spline in numpy (numerics.TensorBSpline term by term, same grid)"


def evaluation(docs: dict, data: dict, *, n_points: int, repeats: int, baseline: str | None) -> dict:
    """The issue-19 rows for the surface documents ``docs`` (key -> document) fitted to ``data`` (key -> X)."""
    load = [round(x, 2) for x in os.getloadavg()]
    with tempfile.TemporaryDirectory(prefix="coefpack-surface-eval-") as tmp:
        jobs = []
        for key, doc in docs.items():
            (Path(tmp) / f"{key}.json").write_text(json.dumps(doc))
            np.save(Path(tmp) / f"{key}.npy", _inside_points(data[key], n_points))
            calls = sorted({c for k, c, *_ in ROWS if k == key}
                           | {a.split("/")[1] for *_, a in ROWS if a and a.split("/")[0] == key})
            jobs.append({"key": key, "doc": str(Path(tmp) / f"{key}.json"), "points": str(Path(tmp) / f"{key}.npy"),
                         "calls": calls})
        spec = Path(tmp) / "spec.json"
        spec.write_text(json.dumps({"jobs": jobs}))
        now, before = [], []
        for _ in range(repeats):
            now.append(_run_child(sys.executable, spec))
            if baseline:
                before.append(_run_child(baseline, spec))
        tree_build = _tree_build_seconds(docs["scattered"], repeats)
    rows = []
    for key, call, row, goal, anchor in ROWS:
        if key not in docs:
            continue
        cell = f"{key}/{call}"
        rate = _rate(n_points, [r[cell] for r in now])
        rows.append({"row": row, "unit": "points/s", "now": rate,
                     "anchor": None if anchor is None else
                     {"name": ANCHOR, **{k: v for k, v in _rate(n_points, [r[anchor] for r in now]).items()
                                         if k != "repeats"}},
                     "before": _rate(n_points, [r[cell] for r in before]) if before else None,
                     "goal": f">= {goal:.0e} points/s", "met": rate["median"] >= goal, "load_average": load})
    rows.append({"row": "validity, cell tree of the 2,250-point scattered hull, built once per range", "unit": "s",
                 "now": _stats(tree_build), "anchor": None, "before": None,
                 "goal": "<= 1 s, once per validity range", "met": statistics.median(tree_build) <= 1.0,
                 "load_average": load})
    return {"issue19": rows, "evaluation_points": n_points, "tensor_forms": tensor_forms(),
            "numpy_rates": numpy_rates()}


def numpy_rates(repeats: int = 5) -> dict:
    """What numpy reaches here: ns per element of ``a * b + c`` (two passes) in cache and out of it,
    and GFlop/s of a 512 x 512 matrix product (the yardsticks of the forms' limits in docs/sweeps.md)."""
    rng = np.random.default_rng(0)
    out = {}
    for label, n in (("in_cache_32k", 1 << 15), ("out_of_cache_8M", 1 << 23)):
        a, b, c = (rng.random(n) for _ in range(3))
        best = min(_seconds(lambda: np.add(np.multiply(a, b), c)) for _ in range(repeats))
        out[f"multiply_add_ns_per_element_{label}"] = round(best / n * 1e9, 3)
    A = rng.random((512, 512))
    best = min(_seconds(lambda: A @ A) for _ in range(repeats))
    out["matmul_512_gflops"] = round(2 * 512 ** 3 / best / 1e9, 2)
    return out


def _seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def _tree_build_seconds(doc: dict, repeats: int) -> list:
    from coefpack.pipeline.pack import numerics
    from coefpack.pipeline.pack.hullcells import HullCells

    v = numerics.Validity.from_dict(doc["validity"])
    a, b = v.hull_equations[:, :-1], v.hull_equations[:, -1]
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        HullCells(normals=a, offsets=b, tolerance=numerics.FACET_TOLERANCE, box_tolerance=v.tolerance)
        out.append(time.perf_counter() - t0)
    return out


def tensor_forms(n_points: int = 20_000, m: int = 6) -> dict:
    """Points/s of the cell-by-cell and the term-by-term tensor evaluation, d = 2, 3, 5, degree 1 and 3."""
    from coefpack.pipeline.pack import numerics
    from coefpack.pipeline.pack.models.surface_tensor import CellContraction

    rng = np.random.default_rng(5)
    out = {}
    for d in (2, 3, 5):
        for k in (1, 3):
            stations = 6  # not-a-knot: 3 cells per input at degree 3, 5 at degree 1
            knots = tuple(np.r_[[0.0] * (k + 1), np.linspace(0, 1, stations - k + 1)[1:-1], [1.0] * (k + 1)]
                          for _ in range(d))
            spline = numerics.TensorBSpline(knots, (k,) * d, rng.normal(size=(stations,) * d + (m,)))
            P = rng.random((n_points, d))
            cells = CellContraction(spline)
            figures = {"flops_per_point_values": 2 * m * (k + 1) ** d,
                       "coefficient_bytes_per_cell": 8 * m * (k + 1) ** d}
            # "reader": surface_tensor's choice (cell by cell, or term by term where that is faster).
            for label, fn in (("reader_values", lambda: cells.evaluate(P, False)),
                              ("reader_jacobian", lambda: cells.evaluate(P, True)),
                              ("terms_values", lambda: _terms(spline, P, gradient=False)),
                              ("terms_jacobian", lambda: _terms(spline, P, gradient=True))):
                fn()
                t0 = time.perf_counter()
                fn()
                figures[f"{label}_points_per_s"] = round(n_points / (time.perf_counter() - t0))
            out[f"d{d}_degree{k}"] = figures
    return out


if __name__ == "__main__":
    print(json.dumps(child(sys.argv[1])))
