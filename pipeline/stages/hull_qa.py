"""QA document of the hull surface: held-out errors, noise, named odd points (seed 000 Fig. 15).

What the report shows of the hull is computed here, through the numpy-only
reader (what the VPP evaluates):

* the cases with the fitted resistance, the residual and the residual in
  units of the estimated noise std;
* grouped cross-validation (:func:`.hull_fit.select_penalty`): every speed
  and every load left out and predicted from the rest, with the largest and
  RMS relative error per left-out level, and how many held-out points fall
  inside the stated 95 % band (``1.96`` std of a new measurement). An
  interpolant's reproduction of its own points is not a QA figure;
* ``outliers``: the cases that break monotonicity in buoyancy (of a falling
  pair, the one further from the surface) and those whose residual exceeds
  three noise std, each by case_id and line, with why;
* the surface and its std on a grid through the data levels (seed 000 Fig. 15).

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import numpy as np

from .. import records
from . import hull_fit

QA_SUBDIVISIONS = (10, 5)      # surface points per data interval in speed and buoyancy (QA grid)
REFINE_WARN = 0.10             # note when a left-out interior speed is predicted more than 10 % off
OUTLIER_STD = 3.0              # residuals beyond this many noise std are named
Z95 = 1.959963984540054        # two-sided 95 % quantile of the normal distribution


def subdivide(levels: np.ndarray, parts: int) -> np.ndarray:
    """``levels`` with ``parts - 1`` evenly spaced points inserted in every interval."""
    t = np.arange(parts) / parts
    inner = (levels[:-1, None] + np.diff(levels)[:, None] * t[None, :]).ravel()
    return np.append(inner, levels[-1])


def cross_validation(selection: hull_fit.Selection, *, y: np.ndarray, R: np.ndarray, levels: dict) -> dict:
    """Per scheme: the error of every left-out level and a summary (relative errors of R)."""
    out = {}
    for scheme, folds in sorted(selection.folds.items()):
        rows, rel_all, abs_all, inside = [], [], [], []
        for f in folds:
            m = f["mask"]
            rel = np.expm1(f["q_pred"] - y[m])                # R_pred / R - 1
            covered = np.abs(f["q_pred"] - y[m]) <= Z95 * f["q_std"]
            rows.append({levels[scheme][0]: float(levels[scheme][1][f["level"]]), "interior": bool(f["interior"]),
                         "n": int(m.sum()), "max_rel_error": float(np.max(np.abs(rel))),
                         "rms_rel_error": float(np.sqrt(np.mean(rel ** 2))),
                         "inside_95_band": int(covered.sum())})
            rel_all.append(rel)
            abs_all.append(rel * R[m])
            inside.append(covered)
        rel_all, abs_all, inside = (np.concatenate(v) for v in (rel_all, abs_all, inside))
        interior = [r["max_rel_error"] for r in rows if r["interior"]]
        out[scheme] = {"levels": rows,
                       "interior_max_rel_error": max(interior) if interior else None,
                       "max_rel_error": float(np.max(np.abs(rel_all))),
                       "rms_rel_error": float(np.sqrt(np.mean(rel_all ** 2))),
                       "rmse_n": float(np.sqrt(np.mean(abs_all ** 2))),
                       "coverage_95": float(np.mean(inside)), "n": int(rel_all.size)}
    return out


def odd_points(table: records.Table, *, R: np.ndarray, R_fit: np.ndarray, z: np.ndarray | None,
               index: tuple) -> tuple[list, list]:
    """``(outliers, non_monotone pairs)``: cases named by case_id (module doc)."""
    iu, iv = index
    ids = [str(c) for c in table.frame["case_id"]]
    dist = np.abs(np.log(R / R_fit))
    named: dict = {}
    pairs = []
    for i in np.unique(iu):
        rows = np.flatnonzero(iu == i)
        rows = rows[np.lexsort((R[rows], iv[rows]))]
        for a_pos, a in enumerate(rows):
            for b in rows[a_pos + 1:]:
                if iv[b] > iv[a] and R[b] < R[a]:
                    odd = a if dist[a] > dist[b] else b
                    pairs.append({"u_mps": float(table.frame["u_mps"].iloc[a]),
                                  "lighter": {"case_id": ids[a], "line": table.line_of(int(a)),
                                              "resistance_n": float(R[a])},
                                  "heavier": {"case_id": ids[b], "line": table.line_of(int(b)),
                                              "resistance_n": float(R[b])},
                                  "odd_case_id": ids[odd]})
                    named.setdefault(int(odd), []).append(
                        f"breaks monotonicity in buoyancy with {ids[b if odd == a else a]}")
    if z is not None:
        for k in np.flatnonzero(np.abs(z) > OUTLIER_STD):
            named.setdefault(int(k), []).append(f"residual {z[k]:+.1f} noise std")
    outliers = [{"case_id": ids[k], "line": table.line_of(k), "quantity": "resistance_n",
                 "u_mps": float(table.frame["u_mps"].iloc[k]),
                 "buoyancy_m3": float(table.frame["buoyancy_m3"].iloc[k]),
                 "resistance_n": float(R[k]), "resistance_fit_n": float(R_fit[k]),
                 "reason": "; ".join(why), "kept": True} for k, why in sorted(named.items())]
    return outliers, pairs


def build_qa(*, table: records.Table, doc: dict, selection: hull_fit.Selection, fit: hull_fit.SplineFit,
             y: np.ndarray, levels: tuple, index: tuple, noise_var: float) -> tuple[dict, dict, list]:
    """``(qa document, doc["fit"] summary, notes)`` of the fitted hull document ``doc``."""
    from ..pack.models.hull import HullModel

    reader = HullModel.from_dict(doc)
    frame = table.frame
    ul, vl = levels
    u, V, R = (frame[c].to_numpy(float) for c in ("u_mps", "buoyancy_m3", "resistance_n"))
    R_fit, R_std = reader.resistance_n(u, V, with_std=True)
    sigma = float(np.sqrt(noise_var))
    z = np.log(R / R_fit) / sigma if sigma > 0 else None
    cv = cross_validation(selection, y=y, R=R,
                          levels={"leave_one_speed_out": ("u_mps", ul), "leave_one_load_out": ("buoyancy_m3", vl)})
    outliers, pairs = odd_points(table, R=R, R_fit=R_fit, z=z, index=index)
    gu, gv = subdivide(ul, QA_SUBDIVISIONS[0]), subdivide(vl, QA_SUBDIVISIONS[1])
    dense = reader.resistance_gradient(gu[:, None], gv[None, :])
    _, dense_std = reader.resistance_n(gu[:, None], gv[None, :], with_std=True)
    chosen = selection.penalties[selection.index]
    summary = _fit_summary(fit=fit, chosen=chosen, R=R, R_fit=R_fit, sigma=sigma, dense=dense, cv=cv,
                           outliers=outliers, replicated=hull_fit.replicate_variance(
                               index[0] * vl.size + index[1], y)[1] >= 2)
    notes = _notes(summary, cv, outliers)
    extra = {c: frame[c].astype(float).tolist() for c in ("sinkage_m", "trim_deg") if c in frame.columns}
    qa = {
        "kind": "hull-qa", "path": table.path, "n_cases": int(R.size),
        "grid": doc["grid"], "fit": summary, "validity": doc["validity"],
        "cases": {"case_id": [str(c) for c in frame["case_id"]],
                  "line": [int(x) for x in np.asarray(table.lines)],
                  "u_mps": u.tolist(), "buoyancy_m3": V.tolist(), "resistance_n": R.tolist(),
                  "resistance_fit_n": R_fit.tolist(), "resistance_std_n": R_std.tolist(),
                  "residual_noise_std": None if z is None else z.tolist(), **extra},
        "cross_validation": cv,
        "selection": {"criterion": ("mean over schemes of the held-out mean squared error of "
                                    "ln(R / q) at interior levels" if selection.folds else
                                    "GCV (too few levels to leave one out)"),
                      "candidates_rule": "smoothing fits leave at least max(2, n/10) residual dof",
                      "candidates": [{"aspect": p.aspect, "lambda_relative": p.lam_relative,
                                      "cv_mse_ln": s if np.isfinite(s) else None}
                                     for p, s in zip(selection.penalties, selection.scores)],
                      "chosen": {"aspect": chosen.aspect, "lambda_relative": chosen.lam_relative}},
        "outliers": outliers,
        "non_monotone": pairs,
        # Seed 000 Fig. 15: the surface on a grid through the data levels.
        "surface": {"layout": "resistance_n[i][j] at u_mps[i], buoyancy_m3[j]",
                    "u_mps": gu.tolist(), "buoyancy_m3": gv.tolist(),
                    "resistance_n": dense.resistance_n.tolist(),
                    "resistance_std_n": dense_std.tolist(),
                    "dR_du_n_per_mps": dense.dr_du_n_per_mps.tolist(),
                    "dR_dV_n_per_m3": dense.dr_dbuoyancy_n_per_m3.tolist()},
        "notes": notes,
    }
    return qa, summary, notes


def _fit_summary(*, fit, chosen, R, R_fit, sigma, dense, cv, outliers, replicated: bool) -> dict:
    """``doc["fit"]``: the chosen fit, its noise, shape checks and the headline CV errors."""
    return {
        "method": "interpolation" if fit.interpolant else "smoothing",
        "lambda_relative": chosen.lam_relative, "aspect": chosen.aspect, "effective_dof": fit.edf,
        "n_cases": int(R.size), "noise_std_rel": sigma,
        "noise_source": "replicates" if replicated else ("residuals" if not fit.interpolant else "none"),
        "max_rel_residual": float(np.max(np.abs(R / R_fit - 1.0))),
        "shape_constraints_active": int(fit.n_active),
        "min_dR_dV_n_per_m3": float(np.min(dense.dr_dbuoyancy_n_per_m3)),
        "min_dR_du_n_per_mps": float(np.min(dense.dr_du_n_per_mps)),
        "loso_interior_max_rel_error": cv.get("leave_one_speed_out", {}).get("interior_max_rel_error"),
        "lolo_interior_max_rel_error": cv.get("leave_one_load_out", {}).get("interior_max_rel_error"),
        "odd_case_ids": [o["case_id"] for o in outliers],
    }


def _notes(summary: dict, cv: dict, outliers: list) -> list:
    notes = []
    if summary["shape_constraints_active"]:
        notes.append(f"hull: {summary['shape_constraints_active']} shape constraint(s) active in the surface")
    for o in outliers:
        notes.append(f"hull: case {o['case_id']} (line {o['line']}) kept and fitted as noise: {o['reason']}")
    if not cv:
        notes.append("hull: too few speeds and loads to leave any out; the penalty was chosen by GCV "
                     "and the surface has no held-out error")
    worst = max((r for r in cv.get("leave_one_speed_out", {}).get("levels", []) if r["interior"]),
                key=lambda r: r["max_rel_error"], default=None)
    if worst is not None and worst["max_rel_error"] > REFINE_WARN:
        notes.append(f"hull: the speed grid resolves the resistance curve poorly: leaving out "
                     f"u = {worst['u_mps']:g} m/s, the others predict it {100 * worst['max_rel_error']:.1f} % "
                     f"off; between speeds the surface may miss a wave hump (add speeds there)")
    return notes
