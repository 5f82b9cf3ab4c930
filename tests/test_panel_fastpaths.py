"""The fast paths of the lattice against the reference paths they stand in for.

* The numba kernels (panel/fused.py) against the numpy ones (panel/influence.py): numba is
  imported only for large lattices (``kernels.KERNELS``), so it must not change a single
  result. On every kind of lattice (rings, horseshoes, AVL's planar one with its cores), twin
  sails, with and without the image plane, the influence matrix, the circulations, the
  forces, cl and cdi are compared bit for bit, on a forced kernel choice.
* numpy's inverse (a one-shot run, no scipy import) against scipy's LU: the same solution
  to 1e-12 and a condition number at least gecon's estimate (exact against a lower bound).
* The numpy incidence matrices against scipy.sparse's products, bit for bit.
"""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from coefpack.panel import forces, geometry, kernels, mesh
from coefpack.panel.lattice import Incidence
from coefpack.panel.solver import OnsetFlow, Solver
from test_panel_imports import loaded_after

ROOT = Path(__file__).resolve().parents[1]
CSV = ROOT / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv"

# (lattice kind, wake, forces, image plane height or None, twist deg): every path of the kernels.
CASES = {
    "rings, image plane": ("ring", "onset", "all", 0.0, 0.0),
    "rings, no image, twisted": ("ring", "onset", "all", None, 8.0),
    "horseshoes, image plane": ("horseshoe", "body", "spanwise", 0.0, 0.0),
    "planar with AVL's cores": ("planar", "body", "spanwise", 0.0, 0.0),
}


def _sections(wake, twist_deg):
    sections = mesh.read_sections(CSV)
    if wake == "body":
        # The jib 0.5 m to windward: body-axis legs from its trailing edge then clear the main.
        sections = replace(sections, surfaces=tuple(
            replace(s, le_m=s.le_m + ([0.0, -0.5, 0.0] if s.name == "jib" else 0.0))
            for s in sections.surfaces))
    return geometry.twisted(sections, twist_deg) if twist_deg else sections


def _solved(kernel, kind, wake, booked, mirror_z_m, twist_deg, n_chord=4, n_span=12):
    sections = _sections(wake, twist_deg)
    lattice = geometry.build_lattice(sections, n_chord, n_span, kind=kind)
    flow = OnsetFlow(awa_deg=25.0)
    solver = Solver(lattice, flow, mirror_z_m, wake=wake, forces=booked, kernel=kernel)
    results = [forces.evaluate(solver, flow.rotated(d)) for d in (0.0, 1.0, 2.0, 3.0)]
    return solver, results


def _assert_same_bits(numpy_run, numba_run, n_points: int) -> None:
    """The matrix, every onset's circulations, forces and coefficients, and the velocity induced at
    ``n_points`` random points, bit for bit between the two kernels' solvers."""
    (ref, ref_results), (fast, fast_results) = numpy_run, numba_run
    assert ref.kernel.name == "numpy" and fast.kernel.name == "numba"
    assert len(ref.lattice.names) == 2                     # main and jib: the cross-surface terms too
    assert np.array_equal(ref.aic, fast.aic)
    # Four onsets: two direct Biot-Savart force evaluations, then the kept bound-velocity matrix.
    for a, b in zip(ref_results, fast_results):
        assert np.array_equal(a.gamma, b.gamma)
        assert np.array_equal(a.force_n, b.force_n)
        assert (a.cl, a.cdi, a.cdi_nearfield, a.z_ce_m) == (b.cl, b.cdi, b.cdi_nearfield, b.z_ce_m)
    points = np.random.default_rng(1).uniform(-1.0, 9.0, (n_points, 3))
    gamma = ref_results[0].gamma
    assert np.array_equal(ref.induced_velocity(points, gamma), fast.induced_velocity(points, gamma))


@pytest.mark.parametrize("case", sorted(CASES))
def test_numba_kernels_give_the_numpy_kernels_bits(case):
    pytest.importorskip("numba")
    _assert_same_bits(*(_solved(k, *CASES[case]) for k in ("numpy", "numba")), n_points=50)


@pytest.mark.parametrize("case", ["rings, image plane", "horseshoes, image plane"])
def test_numba_kernels_give_the_numpy_kernels_bits_over_many_blocks(case):
    # The pipeline's 10 x 40 lattice: numba's calls take kernels.NUMBA_BLOCKS_PER_CALL cache-sized
    # blocks of points at once, the numpy kernel's one, and the BLAS products of both still run
    # block by block (influence._dot_rows): products of hundreds of rows round otherwise.
    pytest.importorskip("numba")
    from coefpack.panel import influence

    runs = [_solved(k, *CASES[case], n_chord=10, n_span=40) for k in ("numpy", "numba")]
    (ref, _), (fast, _) = runs
    mid = 0.5 * (ref.lattice.seg_a_m + ref.lattice.seg_b_m)
    assert influence.rows_per_product(ref._n_nodes) * fast.kernel.blocks_per_call < len(mid)
    _assert_same_bits(*runs, n_points=2000)


def test_the_kernel_follows_the_table_and_a_wrong_name_is_refused():
    pytest.importorskip("numba")                           # without it every size takes numpy
    # In a fresh interpreter: numba only where one case pays its start-up, then from fewer panels.
    fresh, loaded = kernels.NUMBA_MIN_PANELS_FRESH, kernels.NUMBA_MIN_PANELS_LOADED
    code = ("from coefpack.panel import kernels as i\n"
            f"print(*[i.kernel_for(n).name for n in (0, {loaded}, {fresh - 1}, {fresh})])\n"
            "i.kernel_for(0, 'numba')\n"
            f"print(*[i.kernel_for(n).name for n in (0, {loaded - 1}, {loaded})])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.split("\n")[:2] == ["numpy numpy numpy numba", "numpy numpy numba"]
    with pytest.raises(ValueError, match="kernel must be one of"):
        kernels.kernel_for(10, "fortran")


def test_the_default_command_line_run_does_not_import_numba():
    # 800 panels (10 x 40 per sail, two sails): below the threshold, numpy's kernels.
    code = ("import coefpack.pipeline.cli as cli\n"
            f"assert cli.main(['panel', {str(CSV)!r}, '--awa-deg', '25']) == 0")
    assert "numba" not in loaded_after(code, watched=("numba",))
    code = ("import coefpack.pipeline.cli as cli\n"
            f"assert cli.main(['panel', {str(CSV)!r}, '--awa-deg', '25', '--n-chord', '10', "
            f"'--n-span', '{kernels.NUMBA_MIN_PANELS_FRESH // 20}']) == 0")
    assert "numba" in loaded_after(code, watched=("numba",))


@pytest.mark.parametrize("case", ["rings, image plane", "horseshoes, image plane"])
def test_the_inverse_solves_as_the_lu_does(case):
    kind, wake, booked, mirror_z_m, twist_deg = CASES[case]
    lattice = geometry.build_lattice(_sections(wake, twist_deg), 6, 20, kind=kind)
    flow = OnsetFlow(awa_deg=25.0)
    solvers = {f: Solver(lattice, flow, mirror_z_m, wake=wake, forces=booked, factorization=f)
               for f in ("lu", "inverse")}
    lu, inv = (forces.evaluate(solvers[f], flow) for f in ("lu", "inverse"))
    assert np.allclose(inv.gamma, lu.gamma, rtol=1e-12, atol=1e-12 * np.abs(lu.gamma).max())
    assert inv.cl == pytest.approx(lu.cl, rel=1e-12) and inv.cdi == pytest.approx(lu.cdi, rel=1e-12)
    aic = solvers["lu"].aic
    norm = float(np.abs(aic).sum(axis=1).max())
    exact = 1.0 / (norm * np.abs(np.linalg.inv(aic)).sum(axis=1).max())
    assert solvers["inverse"].factors.rcond(norm) == pytest.approx(exact, rel=1e-9)
    # gecon estimates ||A^-T||_1 from below: its reciprocal condition number is never smaller.
    assert exact <= solvers["lu"].factors.rcond(norm) * (1 + 1e-9) <= 10.0 * exact
    with pytest.raises(ValueError, match="factorization must be one of"):
        Solver(lattice, flow, mirror_z_m, wake=wake, forces=booked, factorization="qr", check_wake=False)


def test_the_incidence_products_are_scipy_sparse_s_bits():
    sp = pytest.importorskip("scipy.sparse")
    rng = np.random.default_rng(3)
    rows, cols = rng.integers(0, 40, 300), rng.integers(0, 70, 300)
    values = rng.choice([-1.0, 1.0, 0.5], 300)
    ours = Incidence(values, rows, cols, (40, 70))
    theirs = sp.csr_matrix((values, (rows, cols)), shape=(40, 70))
    for x in (rng.standard_normal(70), rng.standard_normal((70, 3))):
        assert np.array_equal(ours @ x, theirs @ x)
    assert np.array_equal(ours.toarray(), theirs.toarray())
    assert np.array_equal(Incidence.identity(5) @ np.arange(5.0), np.arange(5.0))
    with pytest.raises(ValueError, match="incidence of shape"):
        ours @ np.ones(3)


def test_the_lu_solves_on_one_blas_thread(monkeypatch):
    """With several right-hand sides OpenBLAS splits the triangular solves over its threads, whose idle
    spinning then took the second core from the stage beside the twist stage in a build (1-2 s of CPU,
    docs/benchmarks.md): the solves run on one thread whatever the caller set, as the LU does."""
    import scipy.linalg as la
    from threadpoolctl import threadpool_info, threadpool_limits

    from coefpack.panel.factorization import LUFactors

    seen, real = [], la.lu_solve

    def spy(*args, **kwargs):
        seen.append({lib["filepath"]: lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"})
        return real(*args, **kwargs)

    monkeypatch.setattr(la, "lu_solve", spy)
    rng = np.random.default_rng(0)
    aic = rng.standard_normal((60, 60)) + 60.0 * np.eye(60)
    rhs = rng.standard_normal((60, 4))
    with threadpool_limits(limits=2, user_api="blas"):
        x = LUFactors(aic.copy()).solve(rhs)
    assert seen and all(n == 1 for threads in seen for n in threads.values()), seen
    assert np.allclose(aic @ x, rhs, rtol=0.0, atol=1e-12)
