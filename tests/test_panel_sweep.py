"""``coefpack sweep`` (issue 18 item 5): our lattice over a trim grid into a [[sweep]] file,
one factorization per geometry, the same bytes on a process pool and a Dask cluster, resumable."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coefpack.panel import forces, geometry
from coefpack.panel.solver import OnsetFlow
from coefpack.pipeline.cli import main

DEMO_CSV = Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv"
GRID = ["--grid", "awa_deg=20:40:5", "twist_deg=0:20:5", "--n-chord", "4", "--n-span", "12"]


def sweep(out, *extra, sections=DEMO_CSV):
    return main(["sweep", str(sections), *GRID, "--out", str(out), *extra])


def rows(path):
    lines = [ln for ln in Path(path).read_text(encoding="utf-8").splitlines() if not ln.startswith("#")]
    header = lines[0].split(",")
    return [dict(zip(header, ln.split(","))) for ln in lines[1:]]


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "bem" / "lattice.csv"
    assert sweep(out, "--workers", "2") == 0
    return out


def test_rows_are_the_lattice_solved_directly(local_run):
    got = rows(local_run)
    assert len(got) == 25 and [r["case_id"] for r in got[:2]] == ["sw-00001", "sw-00002"]
    demo = geometry.read_sections_csv(DEMO_CSV)
    area = float(geometry.build_lattice(demo, 4, 12).surface_area_m2().sum())
    for row in (got[0], got[13], got[-1]):
        twist, awa = float(row["twist_deg"]), float(row["awa_deg"])
        # Frozen legs: the geometry's solver has its legs along the middle onset, 30 deg.
        lat = geometry.build_lattice(geometry.twisted(demo, twist), 4, 12)
        solver = forces.Solver(lat, OnsetFlow(awa_deg=30.0), 0.0)
        r = forces.evaluate(solver, OnsetFlow(awa_deg=awa), reference_area_m2=area)
        assert float(row["cl"]) == pytest.approx(r.cl, rel=1e-12)
        assert float(row["cdi"]) == pytest.approx(r.cdi, rel=1e-12)
        assert float(row["z_ce_m"]) == pytest.approx(r.z_ce_m, rel=1e-12)
        cf = np.array([float(row[c]) for c in ("cfx", "cfy", "cfz")])
        lift = np.array([np.sin(np.radians(awa)), np.cos(np.radians(awa)), 0.0])
        assert cf @ lift == pytest.approx(r.cl, rel=1e-9)             # forces and lift agree


def test_one_factorization_per_geometry(monkeypatch, tmp_path):
    from coefpack.panel import factorization
    from coefpack.panel import sweep as sweep_module

    calls = []
    real = factorization.factorize
    monkeypatch.setattr(factorization, "factorize", lambda a: calls.append(1) or real(a))
    spec = sweep_module.SweepSpec(str(DEMO_CSV), "x", awa_deg=(20.0, 30.0, 40.0), twist_deg=(0.0, 10.0),
                                  mirror_z_m=0.0, n_chord=3, n_span=8)
    with __import__("concurrent.futures").futures.ThreadPoolExecutor(1) as pool:
        sweep_module.run_sweep(spec, tmp_path / "s.csv", executor=pool)
    assert len(calls) == 2


def test_a_dask_cluster_writes_the_same_bytes(local_run, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster:
        out = tmp_path / "dask.csv"
        assert sweep(out, "--scheduler", cluster.scheduler_address) == 0
    assert out.read_bytes() == local_run.read_bytes()


def test_an_interrupted_run_resumes_from_the_rows_written(local_run, tmp_path, capsys):
    text = local_run.read_text(encoding="utf-8")
    lines = text.splitlines(keepends=True)
    # Interrupted after two geometries and half a row of the third.
    out = tmp_path / "resume.csv"
    out.write_text("".join(lines[:3 + 10]) + lines[13][:20], encoding="utf-8")
    capsys.readouterr()
    assert sweep(out, "--workers", "1") == 0
    assert "15 computed, 10 resumed" in capsys.readouterr().out
    assert out.read_bytes() == local_run.read_bytes()
    assert sweep(out, "--workers", "1") == 0                        # complete: nothing to do
    assert "0 computed, 25 resumed" in capsys.readouterr().out


def test_a_file_that_is_not_this_sweep_is_refused_and_kept(tmp_path, capsys):
    out = tmp_path / "other.csv"
    out.write_text("case_id,awa_deg\nx,1\n", encoding="utf-8")
    assert sweep(out) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not a partial run of this sweep" in err[0]
    assert out.read_text(encoding="utf-8") == "case_id,awa_deg\nx,1\n"


@pytest.mark.parametrize("grid, message", [(["awa_deg=20:40"], "expected lo:hi:n"),
                                           (["speed=1:2:3"], "NAME one of awa_deg, twist_deg"),
                                           (["awa_deg=nan,3"], "finite and distinct")])
def test_bad_grids_are_usage_errors(grid, message, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["sweep", str(DEMO_CSV), "--grid", *grid, "--out", str(tmp_path / "x.csv")])
    assert exc.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "x.csv").exists()


def test_the_sweep_file_is_a_raw_data_sweep_the_stage_fits(local_run):
    from coefpack.pipeline.ingest import read_sweep
    from coefpack.pipeline.records import SweepConfig
    from coefpack.pipeline.stages.sweeps import fit_sweep

    inputs, outputs = ("awa_deg", "twist_deg"), ("cl", "cdi", "z_ce_m")
    table = read_sweep(str(local_run), local_run.read_bytes(), inputs, outputs)
    out = fit_sweep(table, SweepConfig(name="lattice", file="bem/lattice.csv", inputs=inputs, outputs=outputs,
                                       independent=True))  # a deterministic solver: independent points
    qa = out.qa["surface/lattice"]
    assert "surface/lattice" in out.models and qa["points"] == 25
    # The lattice's cl over (awa, twist) is smooth: the chosen surface predicts held-out points
    # to 2 % of the range (cross-validated, 5 folds).
    assert qa["outputs"]["cl"]["candidates"][qa["outputs"]["cl"]["chosen"]]["cv_nrmse"] < 0.02


def test_errors_cross_process_boundaries_intact():
    import pickle

    from coefpack.errors import DataError, FitError
    from coefpack.panel.wake import IllPosedWakeError

    for err in (DataError("a.csv", "bad", 3, "x"), IllPosedWakeError("s.csv", "wake", line=4), FitError("m", "no")):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err) and str(back) == str(err) and back.__dict__ == err.__dict__


def test_a_geometry_the_lattice_refuses_stops_the_sweep_in_one_line(capsys, tmp_path):
    out = tmp_path / "bad.csv"
    # Legs frozen along awa 10 deg: the demo jib's wake lies in the main's plane.
    code = main(["sweep", str(DEMO_CSV), "--grid", "awa_deg=5:15:3", "twist_deg=0:10:2", "--n-chord", "3",
                 "--n-span", "8", "--out", str(out), "--workers", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "wake of 'jib' lies in the plane of 'main'" in err[0]
    assert not out.exists()


def test_onsets_from_abaft_the_sails_are_refused(capsys, tmp_path):
    out = tmp_path / "downwind.csv"
    code = main(["sweep", str(DEMO_CSV), "--grid", "awa_deg=30:110:3", "--n-chord", "3", "--n-span", "8",
                 "--out", str(out), "--workers", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "awa 110 deg (twist 0 deg) meets a sail more than 90 deg" in err[0]
    assert not out.exists()


def test_a_horseshoe_sweep_solves_horseshoes_and_ring_headers_stay_as_before(tmp_path):
    from coefpack.panel.sweep import SweepSpec

    out = tmp_path / "hs.csv"
    # The main alone: horseshoes take the body-axis wake only, along which the jib's legs would
    # run in the main's lee (refused).
    main_csv = tmp_path / "main.csv"
    main_csv.write_text("".join(x for x in DEMO_CSV.read_text(encoding="utf-8").splitlines(keepends=True)
                                if not x.startswith("jib")), encoding="utf-8")
    assert main(["sweep", str(main_csv), "--grid", "awa_deg=20,30", "--n-chord", "3", "--n-span", "6",
                 "--lattice", "horseshoe", "--wake", "body", "--workers", "1", "--out", str(out)]) == 0
    demo = geometry.read_sections_csv(main_csv)
    area = float(geometry.build_lattice(demo, 3, 6).surface_area_m2().sum())
    lat = geometry.build_lattice(demo, 3, 6, kind="horseshoe")
    r = forces.evaluate(forces.Solver(lat, OnsetFlow(awa_deg=25.0), 0.0, wake="body"), OnsetFlow(awa_deg=30.0),
                        reference_area_m2=area)
    assert float(rows(out)[1]["cl"]) == pytest.approx(r.cl, rel=1e-12)
    assert '"lattice": "horseshoe"' in out.read_text(encoding="utf-8").splitlines()[0]
    # A ring sweep's header is the one files written before the option carry, so they resume.
    ring = SweepSpec(sections_file="s.csv", sections_sha256="0", awa_deg=(20.0,), twist_deg=(0.0,), mirror_z_m=0.0)
    assert "lattice" not in ring.header()
