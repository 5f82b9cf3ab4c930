"""Benchmark of the sweep stage at seed 001's size (sec. 6.2): 2,250 points, 6 outputs.

``run()`` fits and evaluates two generated sweeps over five inputs
(``awa_deg, m_tv, m_hr, j_tv, j_hr``) with six outputs (``cfx .. cmz``):

* ``grid``: a full grid of 6 x 5 x 5 x 5 x 3 = 2,250 stations,
* ``scattered``: 2,250 quasi-random points (a scrambled Sobol' set, fixed seed),

and reports the fit time, the chosen candidates, the time to build the reader
and the evaluation throughput (points per second) of ``predict`` and
``jacobian`` on 100,000 points inside the data's hull. A third case fits the
demo campaign's sweep (``raw_data/nacra17-demo/bem/sails.csv``, 2,500 points,
moments moved from the panel-code origin) through ingest, and adds every
output's chosen candidate with its CV RMSE, the best CV RMSE of each family,
and the largest error against the generator's function at 20,000 random
points (relative to the output's range): the figures of docs/sweeps.md. Run
it with ``python bench/bench_sweeps.py``; nothing is written.

``run()`` also gives the evaluation rows of issue 19 (``"issue19"``, from
``bench/surface_eval.py``): the chosen surfaces of both sweeps, the grid's
interpolating tensor spline (``model = "spline"``), the validity test alone
and its cell tree's build, each timed with this code and with
the checkout named by ``COEFPACK_BENCH_BEFORE`` (bench/table.py; unset: none) (``--eval-baseline``) in alternating
child processes, beside the term-by-term tensor B-spline as anchor; plus the
tensor forms for d = 2, 3, 5 and what numpy reaches here. Quick by default
(20,000 points, one repeat, the ``make bench`` mode); ``--full`` uses 100,000
points, three repeats and adds a 20,000-point scattered sweep (pu_rbf);
``--repeats N`` sets the repeats.

``python bench/bench_sweeps.py --scaling`` measures how the stage grows: the
scattered sweep (``panel_like``, 6 outputs) at n = 500 ... 20,000 points, each
fitted in a child process (fit time, peak RSS of the child, evaluation
throughput of ``predict`` and ``jacobian``, the chosen candidates), and the
exponent of a least-squares fit ``t ~ n^p`` over 2,000-20,000 points.
``--python PATH`` runs the children with another interpreter; ``--baseline
PATH`` also runs them with the venv of an older checkout (whose installed
``coefpack`` is then measured), alternating per size so that before and
after see the same load; ``--timeout S`` stops a child after S seconds and
reports it (``stopped_after_s``).
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from coefpack.pipeline import records
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.pack.models.surface import ResponseSurface
from coefpack.pipeline.stages.sweeps import fit_sweep

sys.path.insert(0, str(Path(__file__).resolve().parent))
import surface_eval  # noqa: E402  (the evaluation rows; a sibling file, not a package)

INPUTS = ("awa_deg", "m_tv", "m_hr", "j_tv", "j_hr")
OUTPUTS = ("cfx", "cfy", "cfz", "cmx", "cmy", "cmz")
LOWER = np.array([9.0, -1.0, 0.0, -1.0, 0.0])
UPPER = np.array([24.0, 1.0, 1.0, 1.0, 1.0])
N_EVAL = 100_000
#: Evaluation points of the quick mode (``make bench``).
N_EVAL_QUICK = 20_000
#: The "before" checkout's interpreter (bench/table.py): the "before" of the evaluation rows.
from table import before_python, peak_rss_mib  # noqa: E402  (bench/table.py)

BASELINE = before_python()


def panel_like(X: np.ndarray) -> np.ndarray:
    """Smooth, panel-code-like coefficients: lift linear in the trims, drag parabolic in lift."""
    awa = np.radians(X[:, 0])
    m_tv, m_hr, j_tv, j_hr = X[:, 1:].T
    cl = 1.1 + 0.25 * m_tv + 0.12 * m_hr + 0.10 * j_tv + 0.05 * j_hr
    cd = 0.03 + 0.08 * cl ** 2 + 0.01 * m_hr * j_hr
    cfx = cl * np.sin(awa) - cd * np.cos(awa)
    cfy = cl * np.cos(awa) + cd * np.sin(awa)
    cfz = -0.02 * cl * (1 + 0.3 * j_tv)
    z_ce = 4.0 + 0.4 * m_hr - 0.2 * j_hr
    return np.column_stack([cfx, cfy, cfz, -z_ce * cfy / 4.1, z_ce * cfx / 4.1, 0.3 * cfy - 0.1 * cfx])


def grid_points() -> np.ndarray:
    axes = [np.linspace(LOWER[i], UPPER[i], n) for i, n in enumerate((6, 5, 5, 5, 3))]
    return np.array(list(itertools.product(*axes)))


def scattered_points(n: int = 2250) -> np.ndarray:
    from scipy.stats import qmc
    with warnings.catch_warnings():  # seed 001's 2,250 is no power of 2; balance is not needed here
        warnings.simplefilter("ignore", UserWarning)
        u = qmc.Sobol(len(INPUTS), scramble=True, seed=1).random(n)
    return LOWER + u * (UPPER - LOWER)


DEMO = Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo"


def _sweep(X: np.ndarray, name: str, model: str | None = None):
    """The table and ``[[sweep]]`` of ``panel_like(X)`` (``model`` forces a family)."""
    frame = pd.DataFrame(np.column_stack([X, panel_like(X)]), columns=INPUTS + OUTPUTS)
    table = records.Table(f"bem/{name}.csv", frame, np.arange(len(frame)) + 2, "sweep")
    config = records.SweepConfig(name, f"bem/{name}.csv", INPUTS, OUTPUTS,
                                 moment_point_m=(0.0, 0.0, 0.0), vpp_origin_m=(0.5, 0.0, -0.2),
                                 reference_area_m2=16.8, reference_length_m=4.1, model=model, independent=True)
    return table, config


def _fit(X: np.ndarray, name: str, model: str | None = None) -> dict:
    """The surface document of ``panel_like(X)`` fitted by the stage."""
    return fit_sweep(*_sweep(X, name, model), seed=0).models[f"surface/{name}"]


def _case(X: np.ndarray, name: str, table=None, config=None, n_eval: int = N_EVAL) -> tuple[dict, object]:
    """Figures of one fit and its ``StageOutput``; ``table``/``config`` default to ``panel_like(X)``."""
    if table is None:
        table, config = _sweep(X, name)
    t0 = time.perf_counter()
    out = fit_sweep(table, config, seed=0)
    t_fit = time.perf_counter() - t0
    doc = out.models[f"surface/{name}"]
    t0 = time.perf_counter()
    surf = ResponseSurface.from_dict(doc)
    t_load = time.perf_counter() - t0
    # Evaluation points: random convex combinations of data points lie in the hull.
    rng = np.random.default_rng(2)
    pick = rng.integers(0, X.shape[0], size=(n_eval, 3))
    w = rng.dirichlet(np.ones(3), size=n_eval)
    P = np.einsum("nk,nkd->nd", w, X[pick])
    kwargs = {c: P[:, i] for i, c in enumerate(INPUTS)}
    t0 = time.perf_counter()
    surf.predict(**kwargs)
    t_pred = time.perf_counter() - t0
    t0 = time.perf_counter()
    surf.jacobian(**kwargs)
    t_jac = time.perf_counter() - t0
    # The surfaces alone, without the validity check (a scattered sweep's
    # convex hull has thousands of facets, tested for every point).
    t0 = time.perf_counter()
    surf.evaluate(P, gradient=True)
    t_raw = time.perf_counter() - t0
    qa = out.qa[f"surface/{name}"]
    return {
        "points": int(X.shape[0]), "outputs": len(OUTPUTS), "grid": qa["grid"]["kind"],
        "fit_s": round(t_fit, 3), "load_s": round(t_load, 4),
        "chosen": {o: v["chosen"] for o, v in qa["outputs"].items()},
        "max_rel_residual": max(v["max_rel_residual"] for v in qa["outputs"].values()),
        "document_bytes": len(json.dumps(doc, sort_keys=True)),
        "predict_points_per_s": round(n_eval / t_pred),
        "jacobian_points_per_s": round(n_eval / t_jac),
        "evaluate_with_jacobian_no_validity_points_per_s": round(n_eval / t_raw),
    }, out


def _demo() -> dict:
    from coefpack.synthetic import ac75

    campaign = ingest(DEMO)
    config = campaign.config.sweeps[0]
    table = campaign.sweeps[config.name]
    X = table.frame[list(INPUTS)].to_numpy(dtype=float)
    figures, out = _case(X, config.name, table, config)
    qa = out.qa[f"surface/{config.name}"]
    surf = ResponseSurface.from_dict(out.models[f"surface/{config.name}"])
    P = surf.validity.lower + np.random.default_rng(3).random((20_000, len(INPUTS))) * (
        surf.validity.upper - surf.validity.lower)
    cf, cm = ac75.coefficients_about(ac75.VPP_ORIGIN_M, *P.T)
    truth = np.column_stack([cf, cm])
    err = np.abs(surf.evaluate(P) - truth).max(axis=0) / np.ptp(truth, axis=0)
    per_output = {}
    for j, (o, v) in enumerate(qa["outputs"].items()):
        cands = v["candidates"]
        best = {}
        for name, sc in cands.items():
            f = sc["family"]
            if sc.get("cv_rmse") is not None and (f not in best or sc["cv_rmse"] < best[f][1]):
                best[f] = (name, sc["cv_rmse"])
        per_output[o] = {"chosen": v["chosen"], "cv_rmse_chosen": cands[v["chosen"]]["cv_rmse"],
                         "best_per_family": {f: {"candidate": n, "cv_rmse": r} for f, (n, r) in best.items()},
                         "max_rel_residual_at_points": v["max_rel_residual"],
                         "max_err_vs_generator_rel_range": float(err[j])}
    figures["outputs_detail"] = per_output
    return figures


def run(*, full: bool = False, baseline: str | None = BASELINE, repeats: int | None = None) -> dict:
    """Fit and evaluate both 2,250-point sweeps and the demo sweep; return the measurements.

    ``"issue19"`` holds the evaluation rows of issue 19 (``surface_eval.py``): by default the quick
    mode (20,000 points, one repeat); with ``full`` 100,000 points, three repeats and a
    20,000-point scattered sweep; ``repeats`` overrides the repeats of either.
    """
    n_eval = N_EVAL if full else N_EVAL_QUICK
    data = {"grid": grid_points(), "scattered": scattered_points()}
    grid, grid_out = _case(data["grid"], "bench-grid", n_eval=n_eval)
    scattered, scattered_out = _case(data["scattered"], "bench-scattered", n_eval=n_eval)
    docs = {"grid": grid_out.models["surface/bench-grid"],
            "scattered": scattered_out.models["surface/bench-scattered"],
            "spline": _fit(data["grid"], "bench-grid", model="spline")}
    data["spline"] = data["grid"]
    if full:
        data["s20000"] = scattered_points(20_000)
        docs["s20000"] = _fit(data["s20000"], "bench-scattered")
    out = {"grid": grid, "scattered": scattered, "demo": _demo()}
    out.update(surface_eval.evaluation(docs, data, n_points=n_eval,
                                       repeats=repeats or (3 if full else 1), baseline=baseline))
    return out


SCALING_SIZES = (500, 1_000, 2_000, 5_000, 10_000, 20_000)
#: Evaluation points per size in the scaling run (kept small: it runs six times).
N_EVAL_SCALING = 20_000


def _scaling_child(n: int) -> dict:
    """One scattered sweep of ``n`` points: fit time, throughput, chosen candidates, peak RSS."""
    figures, out = _case(scattered_points(n), "bench-scattered", n_eval=N_EVAL_SCALING)
    qa = out.qa["surface/bench-scattered"]
    figures["skipped"] = qa["cross_validation"]["not_applicable"]
    figures["peak_rss_mb"] = round(peak_rss_mib(), 1)
    return figures


def exponent(sizes, seconds, lo: int = 2_000, hi: int = 20_000):
    """Least-squares ``p`` of ``t ~ n^p`` over the sizes in ``[lo, hi]`` (None below two sizes)."""
    pts = [(n, t) for n, t in zip(sizes, seconds) if lo <= n <= hi and t is not None]
    if len(pts) < 2:
        return None
    n, t = np.log(np.array(pts, dtype=float)).T
    return float(np.polyfit(n, t, 1)[0])


def _child(python: str, n: int, timeout: float) -> dict:
    """One scaling size in a child process of ``python``; a stopped or failed child says so."""
    try:
        done = subprocess.run([python, __file__, "--child", str(n)], capture_output=True, text=True,
                              timeout=timeout, check=True)
        return json.loads(done.stdout.strip().splitlines()[-1])
    except subprocess.TimeoutExpired:
        return {"points": n, "fit_s": None, "stopped_after_s": timeout}
    except subprocess.CalledProcessError as exc:
        return {"points": n, "fit_s": None, "error": exc.stderr.strip().splitlines()[-1:]}


def scaling(python: str = sys.executable, timeout: float = 600.0, sizes=SCALING_SIZES,
            baseline: str | None = None) -> dict:
    """Fit every size in a child process of ``python`` and, with ``baseline`` (another
    interpreter, e.g. the venv of main), of that one too, alternating per size so that both
    see the same machine load. A runner stops at its first size past ``timeout``."""
    runners = {"after": python, **({"before": baseline} if baseline else {})}
    rows = {name: [] for name in runners}
    for n in sizes:
        for name, exe in runners.items():
            if rows[name] and rows[name][-1]["fit_s"] is None:
                continue  # larger sizes take longer still
            rows[name].append(_child(exe, n, timeout))
    return {name: {"python": exe, "sizes": rows[name],
                   "exponent_2000_20000": exponent([r["points"] for r in rows[name]],
                                                   [r["fit_s"] for r in rows[name]])}
            for name, exe in runners.items()}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scaling", action="store_true", help="fit n = 500 ... 20,000 scattered points")
    parser.add_argument("--python", default=sys.executable, help="interpreter of the scaling children")
    parser.add_argument("--baseline", help="interpreter of an older checkout, measured alternately")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per scaling child")
    parser.add_argument("--sizes", type=int, nargs="*", default=list(SCALING_SIZES))
    parser.add_argument("--child", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--full", action="store_true", help="evaluation rows on 100,000 points, 3 repeats, "
                        "and the 20,000-point sweep (default: the quick mode of make bench)")
    parser.add_argument("--repeats", type=int, help="repeats of the evaluation rows (default 1, 3 with --full)")
    parser.add_argument("--eval-baseline", default=BASELINE, help="interpreter of an older checkout (the rows' before)")
    args = parser.parse_args()
    if args.child:
        print(json.dumps(_scaling_child(args.child)))
    elif args.scaling:
        print(json.dumps(scaling(args.python, args.timeout, args.sizes, args.baseline), indent=2))
    else:
        print(json.dumps(run(full=args.full, baseline=args.eval_baseline, repeats=args.repeats), indent=2))
