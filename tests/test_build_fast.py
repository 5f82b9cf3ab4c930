"""The fast build (issue 19 item 2): stage tasks in worker processes, and the sweeps' cheaper numerics.

Every speed-up here must leave the numbers alone: the parallel build's pack is
byte-identical to the serial one, its errors are the serial build's, and the
rewritten numerics equal their dense definitions.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from coefpack.pipeline import taskpool
from coefpack.pipeline.build import Build, build_campaign
from coefpack.pipeline.errors import FitError
from coefpack.pipeline.stages import sweep_rbf
from coefpack.pipeline.stages.sweep_estimators import SPLINE_MAX_DEGREE, TensorSplineSurface

from conftest import DEMO, FILES, tree_digest, write_campaign
from test_sweeps import SWEEP_TOML, ac75_slice, config, scattered, sweep_csv, table

FOIL_AND_SWEEP = SWEEP_TOML + """
[[foil]]
name = "daggerboard"
file = "cfd/daggerboard.csv"

[[foil]]
name = "rudder"
file = "cfd/rudder.csv"

[hull]
file = "cfd/hull.csv"
"""


@pytest.fixture
def four_task_campaign(tmp_path):
    """Two foils, the hull (the demo's files) and a 60-point sweep: four independent tasks."""
    files = {f"cfd/{f}.csv": (DEMO / "cfd" / f"{f}.csv").read_text() for f in ("daggerboard", "rudder", "hull")}
    files["bem/sails.csv"] = sweep_csv(scattered(60))
    return write_campaign(tmp_path / "raw" / "mini", toml=FOIL_AND_SWEEP, files=files)


def test_parallel_build_is_byte_identical_to_the_serial_build(tmp_path, four_task_campaign, monkeypatch):
    started = []
    real = taskpool.TaskPool.submit
    monkeypatch.setattr(taskpool.TaskPool, "submit", lambda self, key, compute: started.append(key[0])
                        or real(self, key, compute))
    serial, _ = build_campaign(four_task_campaign, out_dir=tmp_path / "serial", workers=1)
    assert started == []  # one worker: every task in this process, as before
    parallel, result = build_campaign(four_task_campaign, out_dir=tmp_path / "parallel", workers=2)
    # every task went to a worker, the latest stage of the table first
    assert started == ["surface/bem-sails", "hull", "foil/daggerboard", "foil/rudder"]
    assert tree_digest(serial) == tree_digest(parallel)
    assert set(result.seconds) == set(started) and list(result.outputs) == \
        ["foil/daggerboard", "foil/rudder", "hull", "surface/bem-sails"]


def test_parallel_build_uses_and_fills_the_cache_like_the_serial_one(tmp_path, four_task_campaign):
    cache = tmp_path / "cache"
    first, _ = build_campaign(four_task_campaign, out_dir=tmp_path / "a", cache_dir=cache, workers=2)
    again = Build(four_task_campaign, cache_dir=cache, workers=2).run()
    assert sorted(again.cache_hits) == ["foil/daggerboard", "foil/rudder", "hull", "surface/bem-sails"]
    assert again.seconds == {}
    serial = Build(four_task_campaign, cache_dir=None, workers=1).run()
    assert again.files == serial.files


def test_a_task_failing_in_a_worker_raises_the_serial_builds_error(tmp_path):
    # Two stages fail: the foil (too few converged cases) and the sweep (4 points for 3 inputs). The
    # sweep starts first in the pool, yet the serial order decides: the foil's error, as serially.
    files = {"cfd/daggerboard.csv": FILES["cfd/daggerboard.csv"],
             "bem/sails.csv": "awa_deg,m_tv,m_hr,cfx\n20,0,0,0.3\n20,1,0,0.35\n30,0,1,0.4\n30,1,1,0.45\n"}
    toml = FOIL_AND_SWEEP.replace('outputs = ["cfx", "cmx"]', 'outputs = ["cfx"]')
    toml = toml.replace('[[foil]]\nname = "rudder"\nfile = "cfd/rudder.csv"\n', "").replace(
        '[hull]\nfile = "cfd/hull.csv"\n', "")
    root = write_campaign(tmp_path / "raw" / "bad", toml=toml, files=files)
    messages = []
    for workers in (1, 2):
        with pytest.raises(FitError) as info:
            build_campaign(root, out_dir=tmp_path / f"out{workers}", workers=workers)
        messages.append(str(info.value))
        assert not (tmp_path / f"out{workers}").exists()
    assert messages[0] == messages[1] and messages[0].startswith("foil/daggerboard:")


def test_a_killed_worker_is_computed_again_in_the_build(tmp_path, four_task_campaign, monkeypatch):
    import os
    import signal

    # The worker dies without a word (as when the kernel ends it for memory): the serial loop computes it.
    monkeypatch.setattr(taskpool, "_work", lambda compute, writer: os.kill(os.getpid(), signal.SIGKILL))
    killed = Build(four_task_campaign, workers=2).run()
    assert killed.files == Build(four_task_campaign, workers=1).run().files


def _dense_roughness(shape, axes, degrees):
    """The roughness rows of every grid node's unit value, built from the definition (no Kronecker algebra).

    Coefficients of the interpolating tensor spline of a node's unit value (SciPy's
    ``make_interp_spline`` one axis after the other), then their second differences along each input
    with 3 or more stations and ``1e-3`` times their first differences along every input.
    """
    n = int(np.prod(shape))
    columns = []
    for node in range(n):
        c = np.zeros(n)
        c[node] = 1.0
        c = c.reshape(shape)
        for i, (a, k) in enumerate(zip(axes, degrees)):
            c = np.moveaxis(make_interp_spline(a, c, k=k, axis=i).c, 0, i)
        rows = [np.diff(c, 2, axis=i).ravel() for i in range(len(shape)) if shape[i] >= 3]
        rows += [1e-3 * np.diff(c, 1, axis=i).ravel() for i in range(len(shape))]
        columns.append(np.concatenate(rows))
    return np.array(columns).T


def test_spline_fill_of_absent_nodes_is_the_least_roughness_fill():
    axes = (np.array([0.0, 1.0, 2.5, 4.0]), np.array([0.0, 1.0]), np.array([-1.0, 0.0, 0.5, 1.5, 3.0]))
    shape = tuple(a.size for a in axes)
    degrees = tuple(min(SPLINE_MAX_DEGREE, s - 1) for s in shape)
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    values = np.column_stack([np.sin(grid[:, 0]) * grid[:, 2], grid[:, 1] + grid[:, 2] ** 2])
    present = np.ones(grid.shape[0], dtype=bool)
    present[np.random.default_rng(1).choice(grid.shape[0], 12, replace=False)] = False
    fit = TensorSplineSurface(axes=axes).fit(grid[present], values[present])
    filled = fit.predict(grid)
    # Truth: the least-squares minimiser of |R v| over the absent nodes, R from the definition.
    R = _dense_roughness(shape, axes, degrees)
    known = np.where(present[:, None], values, 0.0)
    want = np.linalg.lstsq(R[:, ~present], -R @ known, rcond=None)[0]
    assert np.allclose(filled[present], values[present], rtol=0, atol=1e-12)  # it still interpolates
    np.testing.assert_allclose(filled[~present], want, rtol=1e-7, atol=1e-9 * np.abs(want).max())


def test_in_place_kernels_are_scipys_formulas_to_the_last_bit():
    r = np.concatenate([[0.0], np.geomspace(1e-12, 10.0, 498), [1.0, 0.5, 0.0]]).reshape(2, -1)
    want = {"thin_plate_spline": np.array([[x * x * np.log(x) if x > 0 else 0.0 for x in row] for row in r]),
            "cubic": r ** 3, "quintic": -r ** 5}  # SciPy RBFInterpolator's kernels
    for name, (phi, _) in sweep_rbf.KERNELS.items():
        work = r.copy()
        assert np.array_equal(phi(work), want[name]), name


def test_sweep_cross_validation_in_workers_gives_the_serial_document(monkeypatch):
    from coefpack.pipeline.pack.format import canonical_json
    from coefpack.pipeline.stages import output_to_json, sweeps

    axes = np.meshgrid(np.linspace(9.0, 18.0, 5), np.linspace(0.0, 1.0, 4), np.linspace(0.0, 1.0, 3), indexing="ij")
    X = np.stack(axes, axis=-1).reshape(-1, 3)
    Y = ac75_slice(X)
    groups = []
    real = taskpool.TaskPool.submit
    monkeypatch.setattr(taskpool.TaskPool, "submit", lambda self, key, compute: groups.append(key)
                        or real(self, key, compute))
    docs = [canonical_json(output_to_json(sweeps.fit_sweep(table(X, Y), config(), workers=w))) for w in (1, 2)]
    assert groups == [(i,) for i in range(len(groups))] and len(groups) >= 4  # spline, three kernels' groups
    assert docs[0] == docs[1]
    qa = json.loads(docs[1])["qa"]["surface/t"]["outputs"]["cfx"]["candidates"]
    assert {"spline", "rbf:thin_plate_spline", "rbf:quintic", "rbf:cubic+polynomial:2"} <= set(qa)


def test_small_pages_turns_numpys_huge_page_advice_off_and_restores_it():
    from numpy._core import multiarray

    from coefpack.pipeline.build import small_pages

    before = multiarray._set_madvise_hugepage(True)
    try:
        with small_pages():
            assert multiarray._set_madvise_hugepage(False) is False  # off inside (the call returns the old value)
        assert multiarray._set_madvise_hugepage(True) is True  # and on again after
    finally:
        multiarray._set_madvise_hugepage(before)


def test_nested_pools_compute_in_at_most_workers_processes():
    """A worker that opens its own pool lends its slot while it waits: never more busy processes than workers."""
    import multiprocessing
    import time

    ctx = multiprocessing.get_context("fork")
    now, peak = ctx.Value("i", 0), ctx.Value("i", 0)

    def busy():
        with now.get_lock():
            now.value += 1
            peak.value = max(peak.value, now.value)
        time.sleep(0.3)  # long enough to overlap with the others: without the slots 3 would be busy at once
        with now.get_lock():
            now.value -= 1
        return {}

    def outer():
        inner = taskpool.TaskPool(2)
        try:
            for i in range(3):
                inner.submit((i,), busy)
            while inner.busy:
                assert all(doc == {} for _, doc, _ in inner.collect())
        finally:
            inner.close()
        return {"inner": "done"}

    pool, results = taskpool.TaskPool(2), []
    try:
        for key, compute in (("outer",), outer), (("b",), busy), (("c",), busy):
            pool.submit(key, compute)
        while pool.busy:
            results += pool.collect()
    finally:
        pool.close()
    assert sorted((key[0], doc) for key, doc, _ in results) == [("b", {}), ("c", {}), ("outer", {"inner": "done"})]
    assert peak.value == 2 and taskpool._SLOTS is None


ORPHAN_PROBE = """
import os, sys, time
from coefpack.pipeline import taskpool
pidfile = sys.argv[1]
def task():
    with open(pidfile, "w") as f:
        f.write(str(os.getpid()))
    time.sleep(60)  # a long stage
    return {}
pool = taskpool.TaskPool(1)
pool.submit(("long",), task)
while not os.path.exists(pidfile) or not open(pidfile).read():
    time.sleep(0.02)
os.kill(os.getpid(), 9)  # the build killed outright: no cleanup runs
"""


def test_a_worker_ends_when_the_build_that_forked_it_is_killed(tmp_path):
    # Truth: nothing reads a killed build's results, so its workers must not go on computing
    # (and holding its output pipes, on which a waiting caller hung in `make faults`).
    import os
    import subprocess
    import sys
    import time

    pidfile = tmp_path / "worker.pid"
    done = subprocess.run([sys.executable, "-c", ORPHAN_PROBE, str(pidfile)], capture_output=True, timeout=60)
    assert done.returncode == -9
    worker = int(pidfile.read_text())
    deadline = time.monotonic() + 20 * taskpool.ORPHAN_POLL_S + 10.0  # a liveness bound, not a speed figure
    while time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
        except ProcessLookupError:
            return
        time.sleep(0.05)
    os.kill(worker, 9)
    pytest.fail(f"worker {worker} outlived the build that forked it")


def test_a_grouped_sweep_in_workers_gives_the_serial_document(monkeypatch):
    """Leave-one-design-out with the GP, varying and mean candidates, the QA baselines and the row-wise
    check: every candidate and baseline cut into runs of folds over two workers gives the serial
    document byte for byte, and the dearest jobs (the GPs') start first."""
    import pandas as pd

    from coefpack.pipeline import records
    from coefpack.pipeline.pack.format import canonical_json
    from coefpack.pipeline.stages import output_to_json, sweeps

    rng = np.random.default_rng(3)
    X = np.array([[a, b, t] for a, b in rng.uniform(-1.0, 1.0, (8, 2)) for t in np.linspace(0.0, 1.0, 6)])
    y = np.exp(2.0 * X[:, 2]) * (1.0 + 0.3 * X[:, 0] - 0.2 * X[:, 1]) + 0.03 * rng.normal(size=len(X))
    frame = pd.DataFrame(np.column_stack([X, y]), columns=["a", "b", "t", "y"])
    tab = records.Table("g.csv", frame, np.arange(len(frame)) + 2, "sweep")
    cfg = records.SweepConfig("g", "g.csv", ("a", "b", "t"), ("y",), groups=("a", "b"))
    started = []
    real = taskpool.TaskPool.submit
    monkeypatch.setattr(taskpool.TaskPool, "submit", lambda self, key, compute: started.append(key[0])
                        or real(self, key, compute))
    docs = [canonical_json(output_to_json(sweeps.fit_sweep(tab, cfg, workers=w))) for w in (1, 2)]
    assert docs[0] == docs[1]
    qa = json.loads(docs[1])["qa"]["surface/g"]
    assert {"gp:matern52", "varying:1", "mean:varying:1+gp:matern52"} <= set(qa["outputs"]["y"]["candidates"])
    assert set(qa["grouped"]["baselines"]) == {"gradient_boosting", "gp_raw"}
    assert started[:2] == [0, 1]  # the GP candidate's two runs of folds, then the rest
    assert len(started) > 2 * 4


def test_run_all_returns_results_in_order_and_raises_a_failed_jobs_own_error():
    from coefpack.pipeline.taskpool import run_all

    jobs = [(2, lambda: {"job": 0}), (0, lambda: {"job": 1}), (1, lambda: {"job": 2})]
    for workers in (1, 2):
        assert run_all(jobs, workers) == [{"job": 0}, {"job": 1}, {"job": 2}]

    def fails():
        raise FitError("m", "the job's own message")
    with pytest.raises(FitError, match="the job's own message"):
        run_all([(0, lambda: {"ok": 1}), (0, fails)], 2)


def test_cross_validation_of_some_folds_is_the_full_loop_s_rows():
    from coefpack.pipeline.stages import sweep_selection, sweeps

    X = scattered(90, seed=5)
    Y = ac75_slice(X)
    fold = sweep_selection.fold_assignment(X, 5, 0)
    cands, _ = sweep_selection.candidates(X, sweeps.Grid.of(X), fold)
    groups: dict = {}  # the single loop over the folds, share group by share group, polynomials first
    for c in sorted((c for c in cands if not c.members), key=lambda c: c.family != "polynomial"):
        groups.setdefault(c.share or c.name, []).append(c)
    whole = {k: v for g in groups.values() for k, v in sweep_selection._heldout_group(g, X, Y, fold).items()}
    jobs, merge = sweep_selection.heldout_jobs(cands, X, Y, fold, chunks=3)
    assert len(jobs) == 3 * len({c.share or c.name for c in cands if not c.members})
    cut = merge([compute() for _, compute in jobs])
    assert set(cut) == set(whole)
    for name, pred in whole.items():
        assert np.array_equal(cut[name], pred), name
    part = sweep_selection.cross_validate(next(c for c in cands if c.name == "rbf:cubic"), X, Y, fold, only=[1, 3])
    rows = np.isin(fold, [1, 3])
    assert np.array_equal(part[rows], whole["rbf:cubic"][rows]) and np.all(np.isnan(part[~rows]))


def test_a_build_keeps_freed_memory_for_reuse():
    """glibc: after keep_freed_memory, few-MB temporaries freed and allocated again come from the heap,
    with no page faults; by default three of them freed together leave more than the trim threshold
    at the heap's top, which is returned and faulted in again at every pass (the DSYHS GPs' 1.4 M)."""
    import platform
    import subprocess
    import sys

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        pytest.skip("mallopt is glibc's")
    probe = ("import resource, sys, numpy as np\n"
             "from coefpack.pipeline.build import keep_freed_memory\n"
             "kept = keep_freed_memory() if sys.argv[1] == 'keep' else None\n"
             "def faults():\n"
             "    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt\n"
             "for _ in range(3): (np.ones(500_000) + np.ones(500_000)).sum()\n"
             "before = faults()\n"
             "for _ in range(200): (np.ones(500_000) + np.ones(500_000)).sum()\n"
             "print(kept, faults() - before)\n")
    got = {mode: subprocess.run([sys.executable, "-c", probe, mode], capture_output=True, text=True,
                                check=True).stdout.split() for mode in ("keep", "default")}
    assert got["keep"][0] == "True"
    assert int(got["keep"][1]) < 1000 < int(got["default"][1]), got
