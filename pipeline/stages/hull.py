"""Hull resistance response surface (seed 000 sec. 7, Fig. 15).

The CFD matrix of one hull is a full grid of speeds ``u`` (m/s) by buoyancies
``V`` (m^3) — seed 000 ran 3 x 3. The VPP needs ``R(u, V)`` between the
points, and a coarse speed grid cannot resolve the hull's wave hump, so the
surface does not interpolate ``R`` itself but a well-behaved normalized
quantity on a displacement-based axis:

* output: ``q = ln(R / (0.5 rho_water u^2))``, the logarithm of the drag area
  (m^2). Dividing by the dynamic pressure takes out the ``u^2`` growth; the
  logarithm turns the power laws in buoyancy (friction ~ wetted area
  ~ ``V^(1/2)``, wave resistance ~ ``V^(4/3)``) and the multiplicative hump
  into sums that a cubic follows without overshoot;
* buoyancy axis: ``w = ln V``, on which both power laws are straight lines.

Equivalently the surface interpolates the log of the resistance coefficient
``R / (0.5 rho u^2 V^(2/3))``: the two differ by ``(2/3) w``, a linear function
the least-energy interpolant carries unchanged (it has no bending energy); the
monotonicity constraint is on ``q`` itself, i.e. on ``R``.

On the demo campaign's truth (noise-free, 10 speeds x 6 buoyancies) this
choice halves the worst between-point error of interpolating the drag area
on ``V^(2/3)`` (2.9 % against 4.1 %) and of ``R`` itself (11 %); on seed
000's 3 x 3 grid it gives 3.3 % against 7.1 % (``docs/foils-hull.md``).
Both maps are strictly monotone, so the surface still reproduces every CFD
point and ``R`` is increasing in ``V`` exactly when ``q`` is increasing in
``w``.

The surface is a bicubic tensor B-spline with a double knot at every data
level (C1 piecewise cubic, :class:`numerics.TensorBSpline`), chosen as the
interpolant of least bending energy ``\\iint q_xx^2 + 2 q_xy^2 + q_yy^2`` on
the unit-scaled box (in 1-D this is the natural cubic spline). Monotonicity in
buoyancy is imposed as a sufficient linear condition: B-spline coefficients
non-decreasing along the buoyancy index (B-spline bases are non-negative, so
the ``w``-derivative is then non-negative everywhere, also between the data).
When the least-energy interpolant already satisfies it no constraint is used;
otherwise a QP (cvxpy) finds the least-energy monotone interpolant, and its
active set is re-solved exactly (KKT system) so the CFD points are reproduced
to rounding. Feasibility is guaranteed whenever the data are monotone (the
piecewise-linear interpolant is in the C1 space), because data that are not
monotone in buoyancy are refused.

Non-grid input (scattered points, a missing case) is refused with a message
that lists the missing (speed, buoyancy) combinations: a tensor interpolant
needs the full matrix, and silently filling a hole would invent CFD results.

The QA document holds the CFD points, the surface on a grid through them
(seed 000 Fig. 15) and a speed-refinement check: every interior speed is left
out in turn and predicted from the others, which measures how well the speed
grid resolves the wave hump.
"""

from __future__ import annotations

import math

import numpy as np
from threadpoolctl import threadpool_limits

from .. import errors, records
from ..pack import numerics

MODEL = "hull"
QA_SUBDIVISIONS = (10, 5)      # surface points per CFD interval in speed and buoyancy (QA grid)
REFINE_WARN = 0.10             # note when a left-out speed is predicted more than 10 % off
DEGREE = 3
REQUIRED = ("case_id", "u_mps", "buoyancy_m3", "resistance_n")


def _levels(values: np.ndarray) -> np.ndarray:
    v = np.sort(np.asarray(values, dtype=float))
    tol = 1e-9 * max(1.0, float(np.ptp(v)))
    return v[np.concatenate([[True], np.diff(v) > tol])]


def _index(values: np.ndarray, levels: np.ndarray) -> np.ndarray:
    idx = np.searchsorted(levels, values)
    idx = np.clip(idx, 0, levels.size - 1)
    left = np.clip(idx - 1, 0, levels.size - 1)
    return np.where(np.abs(levels[left] - values) < np.abs(levels[idx] - values), left, idx)


def hermite_knots(levels: np.ndarray) -> np.ndarray:
    """Cubic knot vector with clamped ends and a double knot at every interior level."""
    inner = np.repeat(levels[1:-1], 2)
    return np.concatenate([np.repeat(levels[0], DEGREE + 1), inner, np.repeat(levels[-1], DEGREE + 1)])


def _basis(knots: np.ndarray, x: np.ndarray, nu: int = 0) -> np.ndarray:
    """Values (``nu``-th derivative) of every basis function at ``x``, shape (len(x), n_basis)."""
    from scipy.interpolate import BSpline

    n = knots.size - DEGREE - 1
    spl = BSpline(knots, np.eye(n), DEGREE, extrapolate=False)
    if nu:
        spl = spl.derivative(nu)
    out = spl(np.asarray(x, dtype=float))
    return np.nan_to_num(out)


def _gram(knots: np.ndarray, nu: int) -> np.ndarray:
    """``int N_a^(nu) N_b^(nu) dx`` over the knot range, exact by Gauss-Legendre."""
    xg, wg = np.polynomial.legendre.leggauss(DEGREE + 1)
    breaks = np.unique(knots)
    n = knots.size - DEGREE - 1
    G = np.zeros((n, n))
    for a, b in zip(breaks[:-1], breaks[1:]):
        x = 0.5 * (b - a) * xg + 0.5 * (a + b)
        B = _basis(knots, x, nu)
        G += (B * (0.5 * (b - a) * wg)[:, None]).T @ B
    return G


def _kkt(H: np.ndarray, A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimize ``c^T H c`` subject to ``A c = b`` (dense KKT system)."""
    n, m = H.shape[0], A.shape[0]
    K = np.zeros((n + m, n + m))
    K[:n, :n] = 2.0 * H
    K[:n, n:] = A.T
    K[n:, :n] = A
    rhs = np.concatenate([np.zeros(n), b])
    sol = np.linalg.solve(K, rhs)
    return sol[:n]


def fit_surface(u_levels: np.ndarray, s_levels: np.ndarray, Q: np.ndarray):
    """Least-energy C1 bicubic interpolant of ``Q[i, j]`` at ``(u_i, s_j)``, monotone in ``s``.

    Parameters
    ----------
    u_levels : ndarray, shape (nu,)
        First axis (speeds, m/s), increasing.
    s_levels : ndarray, shape (ns,)
        Second axis (here ``ln V``), increasing.
    Q : ndarray, shape (nu, ns)
        Values to interpolate (here the log drag area), non-decreasing along axis 1.

    Returns
    -------
    (numerics.TensorBSpline, int)
        The surface and the number of monotonicity constraints held active.
    """
    tu, ts = hermite_knots(u_levels), hermite_knots(s_levels)
    nu_, ns_ = tu.size - DEGREE - 1, ts.size - DEGREE - 1
    # Energy on the unit-scaled box: scaling each axis to [0, 1] makes the
    # balance between the speed and buoyancy curvature unit-free.
    lu, ls = float(u_levels[-1] - u_levels[0]), float(s_levels[-1] - s_levels[0])
    G0u, G1u, G2u = (_gram(tu, k) for k in (0, 1, 2))
    G0s, G1s, G2s = (_gram(ts, k) for k in (0, 1, 2))
    H = (np.kron(G2u * lu ** 3, G0s / ls) + 2.0 * np.kron(G1u * lu, G1s * ls)
         + np.kron(G0u / lu, G2s * ls ** 3))
    H = 0.5 * (H + H.T)
    A = np.kron(_basis(tu, u_levels), _basis(ts, s_levels))
    b = Q.ravel()
    # Row k of D (speed basis k): D[k, l+1] - D[k, l] >= 0.
    rows = []
    for k in range(nu_):
        for l in range(ns_ - 1):
            r = np.zeros(nu_ * ns_)
            r[k * ns_ + l + 1], r[k * ns_ + l] = 1.0, -1.0
            rows.append(r)
    Cm = np.array(rows)
    scale = max(float(np.max(np.abs(Q))), 1e-300)
    tol = 1e-12 * scale

    c = _kkt(H, A, b)
    n_active = 0
    if np.min(Cm @ c) < -tol:
        c, n_active = _monotone_qp(H, A, b, Cm, scale, tol)
    coef = c.reshape(nu_, ns_, 1)
    return numerics.TensorBSpline((tu, ts), (DEGREE, DEGREE), coef), n_active


def _monotone_qp(H, A, b, Cm, scale, tol):
    import cvxpy as cp

    hs = max(float(np.max(np.abs(H))), 1e-300)
    x = cp.Variable(H.shape[0])
    # H is PSD by construction; psd_wrap skips cvxpy's eigenvalue check.
    prob = cp.Problem(cp.Minimize(cp.quad_form(x, cp.psd_wrap(H / hs))),
                      [A @ x == b / scale, Cm @ x >= 0])
    prob.solve(solver=cp.CLARABEL)
    if x.value is None:
        raise errors.FitError(MODEL, f"no monotone interpolant found ({prob.status})")
    c = np.asarray(x.value) * scale
    # Polish: hold the constraints the QP left (nearly) tight as equalities and
    # solve exactly, so the CFD points are met to rounding rather than to the
    # solver's tolerance; add any that the exact solve then violates.
    slack = Cm @ c
    active = slack <= 1e-6 * scale
    for _ in range(Cm.shape[0] + 1):
        Aeq = np.vstack([A, Cm[active]])
        beq = np.concatenate([b, np.zeros(int(active.sum()))])
        try:
            c_exact = _kkt(H, Aeq, beq)
        except np.linalg.LinAlgError:
            c_exact = np.linalg.lstsq(np.block([[2 * H, Aeq.T], [Aeq, np.zeros((Aeq.shape[0],) * 2)]]),
                                      np.concatenate([np.zeros(H.shape[0]), beq]), rcond=None)[0][:H.shape[0]]
        viol = (Cm @ c_exact) < -tol
        if not viol.any():
            return c_exact, int(active.sum())
        active |= viol
    raise errors.FitError(MODEL, "could not make the surface monotone in buoyancy exactly")


def fit_hull(table: records.Table, config: records.HullConfig, boat: records.BoatConfig) -> records.StageOutput:
    """Fit the hull resistance surface ``R(u, V)`` (seed 000 sec. 7).

    Parameters
    ----------
    table : records.Table
        ``cfd/hull.csv`` in canonical columns: ``case_id``, ``u_mps`` (m/s),
        ``buoyancy_m3`` (m^3), ``resistance_n`` (N); optional ``sinkage_m``,
        ``trim_deg`` (reported, not modelled). Must be a full speed x
        buoyancy grid, one case per combination.
    config : records.HullConfig
    boat : records.BoatConfig
        ``rho_water_kgm3`` (kg/m^3) for the normalization.

    Returns
    -------
    records.StageOutput
        ``models["hull"]`` for :class:`coefpack.pipeline.pack.models.hull.HullModel`
        and ``qa["hull"]``.

    Raises
    ------
    errors.DataError
        Missing column, non-positive speed, buoyancy or resistance,
        two cases at the same (speed, buoyancy).
    errors.FitError
        Not a full grid, fewer than two speeds or buoyancies, or resistance
        falling with buoyancy at some speed.
    """
    # The linear algebra is small (at most a few hundred unknowns): BLAS
    # threads only contend for the cores (up to ten times slower on a busy
    # machine), and one thread gives the same bits whatever the core count.
    with threadpool_limits(limits=1, user_api="blas"):
        return _fit_hull(table, boat)


def _fit_hull(table: records.Table, boat: records.BoatConfig) -> records.StageOutput:
    frame = table.frame.reset_index(drop=True)
    path = table.path
    missing = [c for c in REQUIRED if c not in frame.columns]
    if missing:
        raise errors.DataError(path, f"missing column(s) {', '.join(missing)} for the hull surface",
                               column=missing[0])
    u = frame["u_mps"].to_numpy(float)
    V = frame["buoyancy_m3"].to_numpy(float)
    R = frame["resistance_n"].to_numpy(float)
    for col, vals, what in (("u_mps", u, "speed"), ("buoyancy_m3", V, "buoyancy")):
        bad = np.flatnonzero(~(vals > 0))
        if bad.size:
            raise errors.DataError(path, f"{what} must be positive (got {vals[bad[0]]:g}; {bad.size} "
                                   f"such row(s))", line=table.line_of(int(bad[0])), column=col)
    bad = np.flatnonzero(~(R > 0))
    if bad.size:
        # The surface interpolates ln(R / q): a hull in the water always has drag.
        raise errors.DataError(path, f"resistance must be positive (got {R[bad[0]]:g} N)",
                               line=table.line_of(int(bad[0])), column="resistance_n")

    ul, vl = _levels(u), _levels(V)
    if ul.size < 2 or vl.size < 2:
        raise errors.FitError(MODEL, f"{path} has {ul.size} speed(s) and {vl.size} buoyancy value(s); "
                              f"the surface needs at least two of each")
    iu, iv = _index(u, ul), _index(V, vl)
    cell = -np.ones((ul.size, vl.size), dtype=int)
    for row, (i, j) in enumerate(zip(iu, iv)):
        if cell[i, j] >= 0:
            raise errors.DataError(path, f"two cases at u = {ul[i]:g} m/s, V = {vl[j]:g} m^3 (line "
                                   f"{table.line_of(int(cell[i, j]))} and this one); keep one",
                                   line=table.line_of(row), column="buoyancy_m3")
        cell[i, j] = row
    holes = [(ul[i], vl[j]) for i in range(ul.size) for j in range(vl.size) if cell[i, j] < 0]
    if holes:
        shown = ", ".join(f"(u={a:g} m/s, V={b:g} m^3)" for a, b in holes[:8])
        raise errors.FitError(MODEL, f"{path} is not a full speed x buoyancy grid ({ul.size} speeds x "
                              f"{vl.size} buoyancies, {len(frame)} cases); missing {shown}"
                              f"{' ...' if len(holes) > 8 else ''}. The cubic-spline surface needs "
                              f"every combination; run the missing cases")
    Rg = R[cell]
    for i in range(ul.size):
        drop = np.flatnonzero(np.diff(Rg[i]) < 0)
        if drop.size:
            j = int(drop[0])
            raise errors.FitError(MODEL, f"resistance falls with buoyancy at u = {ul[i]:g} m/s: "
                                  f"{Rg[i, j]:g} N at V = {vl[j]:g} m^3 (line {table.line_of(int(cell[i, j]))}) "
                                  f"but {Rg[i, j + 1]:g} N at V = {vl[j + 1]:g} m^3 (line "
                                  f"{table.line_of(int(cell[i, j + 1]))}); check those CFD cases")

    rho = float(boat.rho_water_kgm3)
    spline, n_active = fit_surface(ul, np.log(vl), log_drag_area(Rg, ul, rho))
    validity = numerics.Validity(("u_mps", "buoyancy_m3"), [ul[0], vl[0]], [ul[-1], vl[-1]])
    doc = {
        "kind": "hull", "name": "hull", "version": 1,
        "units": {"u_mps": "m/s", "buoyancy_m3": "m^3", "resistance_n": "N"},
        "validity": validity.to_dict(),
        "normalization": {
            "kind": "log-drag-area",
            "description": ("spline(u_mps, ln(buoyancy_m3)) = ln(resistance_n / "
                            "(0.5 * rho_water_kgm3 * u_mps**2))"),
            "rho_water_kgm3": rho,
        },
        "spline_inputs": ["u_mps", "ln(buoyancy_m3)"],
        "spline_units": {"inputs": ["m/s", "ln(m^3)"], "output": "ln(m^2)"},
        "spline": spline.to_dict(),
        "grid": {"u_mps": ul.tolist(), "buoyancy_m3": vl.tolist()},
    }
    # Every check below goes through the numpy-only reader, i.e. exactly what
    # the VPP will evaluate.
    from ..pack.models.hull import HullModel

    reader = HullModel.from_dict(doc)
    R_fit = reader.resistance_n(ul[:, None], vl[None, :])
    err = R_fit - Rg
    gu, gv = _subdivide(ul, QA_SUBDIVISIONS[0]), _subdivide(vl, QA_SUBDIVISIONS[1])
    dense = reader.resistance_gradient(gu[:, None], gv[None, :])
    refine = speed_refinement(ul, vl, Rg, rho)
    notes = []
    if n_active:
        notes.append(f"hull: {n_active} monotonicity constraint(s) active in the surface")
    if float(np.min(dense.dr_du_n_per_mps)) < 0:
        i, j = np.unravel_index(int(np.argmin(dense.dr_du_n_per_mps)), dense.dr_du_n_per_mps.shape)
        notes.append(f"hull: resistance falls with speed near u = {gu[i]:.3g} m/s, V = {gv[j]:.3g} m^3 "
                     f"(dR/du = {dense.dr_du_n_per_mps[i, j]:.3g} N/(m/s)); check the CFD matrix")
    if refine["max_rel_error"] is not None and refine["max_rel_error"] > REFINE_WARN:
        worst = max(refine["speeds"], key=lambda r: r["max_rel_error"])
        notes.append(f"hull: the speed grid resolves the resistance curve poorly: leaving out "
                     f"u = {worst['u_mps']:g} m/s, the others predict it {100 * worst['max_rel_error']:.1f} % "
                     f"off; between speeds the surface may miss a wave hump (add CFD speeds there)")
    doc["fit"] = {"max_abs_error_n": float(np.max(np.abs(err))),
                  "max_rel_error": float(np.max(np.abs(err) / Rg)),
                  "monotone_constraints_active": int(n_active),
                  "min_dR_dV_n_per_m3": float(np.min(dense.dr_dbuoyancy_n_per_m3)),
                  "min_dR_du_n_per_mps": float(np.min(dense.dr_du_n_per_mps)),
                  "speed_refinement_max_rel_error": refine["max_rel_error"]}
    extra = {c: frame[c].astype(float).tolist() for c in ("sinkage_m", "trim_deg") if c in frame.columns}
    qa = {
        "kind": "hull-qa", "path": path, "n_cases": int(len(frame)),
        "grid": doc["grid"], "fit": doc["fit"], "validity": validity.to_dict(),
        "cases": {"case_id": [str(c) for c in frame["case_id"]],
                  "line": [int(x) for x in np.asarray(table.lines)],
                  "u_mps": u.tolist(), "buoyancy_m3": V.tolist(), "resistance_n": R.tolist(),
                  "resistance_fit_n": R_fit[iu, iv].tolist(), **extra},
        # Seed 000 Fig. 15: the surface on a grid through the CFD levels.
        "surface": {"layout": "resistance_n[i][j] at u_mps[i], buoyancy_m3[j]",
                    "u_mps": gu.tolist(), "buoyancy_m3": gv.tolist(),
                    "resistance_n": dense.resistance_n.tolist(),
                    "dR_du_n_per_mps": dense.dr_du_n_per_mps.tolist(),
                    "dR_dV_n_per_m3": dense.dr_dbuoyancy_n_per_m3.tolist()},
        "speed_refinement": refine,
        "notes": notes,
    }
    return records.StageOutput(models={MODEL: doc}, qa={MODEL: qa}, notes=tuple(notes))


def log_drag_area(resistance_n: np.ndarray, u_mps: np.ndarray, rho_water_kgm3: float) -> np.ndarray:
    """``ln(R / (0.5 rho u^2))``, the interpolated quantity, ln(m^2).

    Parameters
    ----------
    resistance_n : ndarray, shape (nu, nv)
        Resistance, N, positive.
    u_mps : ndarray, shape (nu,)
        Speeds of the rows, m/s.
    rho_water_kgm3 : float
    """
    return np.log(resistance_n / (0.5 * rho_water_kgm3 * np.asarray(u_mps, dtype=float)[:, None] ** 2))


def _subdivide(levels: np.ndarray, parts: int) -> np.ndarray:
    """``levels`` with ``parts - 1`` evenly spaced points inserted in every interval."""
    t = np.arange(parts) / parts
    inner = (levels[:-1, None] + np.diff(levels)[:, None] * t[None, :]).ravel()
    return np.append(inner, levels[-1])


def speed_refinement(ul: np.ndarray, vl: np.ndarray, Rg: np.ndarray, rho_water_kgm3: float) -> dict:
    """Leave each interior speed out, predict it from the others: the grid's resolution error.

    Parameters
    ----------
    ul, vl : ndarray
        Speed (m/s) and buoyancy (m^3) levels.
    Rg : ndarray, shape (len(ul), len(vl))
        CFD resistance, N.
    rho_water_kgm3 : float

    Returns
    -------
    dict
        ``speeds``: per interior speed ``u_mps`` and the largest relative
        error of its prediction over the buoyancies; ``max_rel_error`` their
        maximum (None with fewer than three speeds).
    """
    rows = []
    w = np.log(vl)
    for i in range(1, ul.size - 1):
        keep = np.arange(ul.size) != i
        spline, _ = fit_surface(ul[keep], w, log_drag_area(Rg[keep], ul[keep], rho_water_kgm3))
        pts = np.column_stack([np.full(vl.size, ul[i]), w])
        pred = np.exp(spline.evaluate(pts)[:, 0]) * 0.5 * rho_water_kgm3 * ul[i] ** 2
        rows.append({"u_mps": float(ul[i]), "max_rel_error": float(np.max(np.abs(pred / Rg[i] - 1.0)))})
    return {"speeds": rows, "max_rel_error": max((r["max_rel_error"] for r in rows), default=None)}
