"""The compact VPP (vpp/): closed-form equilibria, invariants, bad input, and one run on the demo pack.

Closed-form cases use tiny analytic models handed in through the protocols of
``coefpack.vpp.models`` so that the truth is exact; the demo pack is built
once per module into a temporary folder.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from coefpack.vpp import physics
from coefpack.vpp.boat import VARIABLES, default_boat_path, load_boat, parse_boat
from coefpack.vpp.errors import BoatFileError, ModelNeededError, RangeError
from coefpack.vpp.models import Models, models_from_pack, twist_rates
from coefpack.vpp.polar import check_tws
from coefpack.vpp.solve import Condition, solve

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "raw_data" / "nacra17-demo"


# --------------------------------------------------------------------------- #
# Analytic models (the protocols of vpp/models.py)
# --------------------------------------------------------------------------- #
class ConstSail:
    """Drive ``F flat`` along x', side force ``S flat`` to leeward, both acting ``h`` above the origin."""

    name = "aero/const"
    twist_available = False
    ranges = {"awa_deg": (0.0, 180.0), "flat": (0.0, 1.0)}

    def __init__(self, drive_n, side_n, height_m):
        self.drive, self.side, self.h = drive_n, side_n, height_m

    def wrench(self, awa_deg, aws_mps, flat, twist_deg, *, extrapolate=False):
        fl = np.asarray(np.broadcast_arrays(awa_deg, flat)[1], float).ravel()
        f = np.stack([self.drive * fl, self.side * fl, 0.0 * fl], -1)
        m = np.stack([-self.h * f[:, 1], self.h * f[:, 0], 0.0 * fl], -1)   # (0, 0, h) x F
        return f, m


class PitchFoil:
    """Horizontal lift ``c pitch u^2`` (N), no drag, no vertical force."""

    ranges = {"u_mps": (0.01, 100.0), "leeway_deg": (0.0, 10.0), "pitch_deg": (-20.0, 20.0),
              "fly_mm": (-5000.0, 5000.0)}

    def __init__(self, name, c):
        self.name, self.c = name, c

    def forces(self, u_mps, leeway_deg, pitch_deg, fly_mm, *, extrapolate=False):
        u, _, p, _ = (np.asarray(v, float).ravel() for v in np.broadcast_arrays(u_mps, leeway_deg, pitch_deg, fly_mm))
        return self.c * p * u**2, 0.0 * u, 0.0 * u


class QuadraticHull:
    """Resistance ``k u^2`` while the hull is wet."""

    name = "hull"
    ranges = {"u_mps": (0.0, 100.0), "buoyancy_m3": (0.0, 10.0)}

    def __init__(self, k):
        self.k = k

    def resistance(self, u_mps, buoyancy_m3, *, extrapolate=False):
        u, v = (np.asarray(x, float).ravel() for x in np.broadcast_arrays(u_mps, buoyancy_m3))
        return np.where(v > 0, self.k * u**2, 0.0)


def analytic_boat(**bounds):
    """The shipped boat file with everything at the origin's height, so moments are those of the sail only."""
    doc = tomllib.loads(default_boat_path().read_text())
    doc["rig"]["origin_m"] = [0.0, 0.0, 0.0]
    doc["hull"].update(x_m=0.0, y_m=0.0)
    for role in ("daggerboard", "rudder"):
        doc["foils"][role]["force_point_m"] = [doc["foils"][role]["origin_m"][0], 1.12, 0.0]
    doc["bounds"].update(leeway_deg=[0.0, 0.0], heel_deg=[0.0, 0.0], twist_deg=[0.0, 0.0],
                         rudder_angle_deg=[0.0, 0.0], pitch_rudder_lee_deg=[0.0, 0.0],
                         pitch_rudder_wind_deg=[0.0, 0.0], crew_x_m=[-3.0, 3.0])
    doc["bounds"].update(bounds)
    doc["solver"].update(starts=4, maxiter=200)
    return parse_boat(doc, "analytic.toml")


def analytic_models(drive_n, side_n, height_m, k):
    sail = ConstSail(drive_n, side_n, height_m)
    return Models({"upwind": sail, "downwind": sail}, PitchFoil("foil/board", 5.0), PitchFoil("foil/rudder", 0.0),
                  QuadraticHull(k))


@pytest.mark.parametrize("method", ["SLSQP", "trust-constr"])
def test_constant_drive_and_quadratic_drag_reach_sqrt_f_over_k(method):
    boat = analytic_boat()
    models = analytic_models(drive_n=200.0, side_n=100.0, height_m=5.0, k=5.0)   # 500 N m: below M_R
    r = solve(models, boat, Condition(10.0, "upwind", twa_deg=60.0), method=method, starts=2)
    assert r["feasible"] and r["converged"]
    assert r["u_mps"] == pytest.approx(math.sqrt(200.0 / 5.0), abs=1e-6)
    assert r["flat"] == pytest.approx(1.0, abs=1e-6)         # nothing to depower for (interior point: 1e-8 inside)
    assert r["twist_fixed"] and r["twist_deg"] == 0.0


def test_heeling_above_righting_moment_depowers_exactly_enough():
    boat = analytic_boat()
    f, s, h, k = 200.0, 1000.0, 5.0, 5.0
    m_r = boat.g_mps2 * boat.crew_kg * boat.crew_arm_m      # heel fixed at 0
    assert s * h > m_r                                        # full power would capsize
    r = solve(analytic_models(f, s, h, k), boat, Condition(10.0, "upwind", twa_deg=60.0))
    flat = m_r / (s * h)
    assert r["feasible"] and r["converged"]
    assert r["flat"] == pytest.approx(flat, abs=1e-6)
    assert r["heeling_moment_nm"] == pytest.approx(m_r, abs=1e-3)
    assert r["u_mps"] == pytest.approx(math.sqrt(f * flat / k), abs=1e-6)


def test_missing_twist_rates_fix_twist_and_say_so():
    class NoTwist:
        name = "aero/upwind"

        @property
        def dcd_dtwist_per_deg(self):
            raise KeyError("aero/upwind: dcd_dtwist_per_deg is not in this pack")

        dvce_dtwist_per_deg = dcd_dtwist_per_deg

    class Rates:
        name = "aero/upwind"
        has_twist_rates = True
        dcd_dtwist_per_deg, dvce_dtwist_per_deg = 8.62e-4, -2.42e-3

    dcd, dvce, why = twist_rates(NoTwist())
    assert (dcd, dvce) == (0.0, 0.0) and "not in this pack" in why
    assert twist_rates(Rates()) == (8.62e-4, -2.42e-3, None)


# --------------------------------------------------------------------------- #
# Boat file errors
# --------------------------------------------------------------------------- #
def _boat_doc():
    return tomllib.loads(default_boat_path().read_text())


@pytest.mark.parametrize("old, new, key, what", [
    ("crew_kg = 135.0", "crew_kg = 135.0\ncrew_weight_kg = 70.0", "mass.crew_weight_kg", "unknown key"),
    ("heel_deg = [-15.0, 10.0]", "heel_deg = [10.0, -15.0]", "bounds.heel_deg",
     "lower bound 10 is above upper bound -15"),
])
def test_bad_boat_file_names_file_and_key(tmp_path, old, new, key, what):
    p = tmp_path / "boat.toml"
    p.write_text(default_boat_path().read_text().replace(old, new))
    with pytest.raises(BoatFileError) as exc:
        load_boat(p)
    msg = str(exc.value)
    assert str(p) in msg and f"key '{key}'" in msg and what in msg


def test_boat_file_missing_bound_is_an_error():
    doc = _boat_doc()
    del doc["bounds"]["crew_x_m"]
    with pytest.raises(BoatFileError, match=r"key 'bounds\.crew_x_m': missing required key"):
        parse_boat(doc, "b.toml")


# --------------------------------------------------------------------------- #
# The demo pack
# --------------------------------------------------------------------------- #
@pytest.fixture(scope="module")
def demo_path(tmp_path_factory):
    """The demo campaign's aero, foil and hull models as a pack, built without the
    vortex-lattice and sweep stages: the VPP does not need them (no twist rates:
    twist is fixed at 0, which the run must say), and the build stays quick."""
    import re
    import shutil

    from coefpack.pipeline.build import build_campaign

    root = tmp_path_factory.mktemp("vpp")
    campaign = root / "nacra17-demo"
    shutil.copytree(DEMO, campaign, ignore=shutil.ignore_patterns("truth", "bem", "geometry"))
    toml = (DEMO / "campaign.toml").read_text()
    toml = re.sub(r"\n\[sailplan\]\n(?:[^\[].*\n|\n)*", "\n", toml)
    toml = re.sub(r"\n\[\[sweep\]\]\n(?:[^\[].*\n|\n)*", "\n", toml)
    assert "[sailplan]" not in toml and "[[sweep]]" not in toml and "[[foil]]" in toml
    (campaign / "campaign.toml").write_text(toml)
    out = root / "pack"
    build_campaign(campaign, out_dir=out, cache_dir=root / "cache", progress=False)
    return out


@pytest.fixture(scope="module")
def demo_pack(demo_path):
    from coefpack import load_pack

    return load_pack(demo_path)


@pytest.fixture(scope="module")
def demo(demo_pack):
    boat = load_boat(default_boat_path())
    return demo_pack, boat, models_from_pack(demo_pack, boat)


def test_pack_lacking_a_model_is_named(demo_pack):
    doc = _boat_doc()
    doc["foils"]["rudder"]["model"] = "centreboard"
    with pytest.raises(ModelNeededError) as exc:
        models_from_pack(demo_pack, parse_boat(doc, "b.toml"))
    assert "foil/centreboard" in str(exc.value) and "[foils.rudder]" in str(exc.value)
    doc = _boat_doc()
    doc["sails"]["reacher"] = {"twa_deg": [60.0, 120.0]}
    with pytest.raises(ModelNeededError, match="aero/reacher"):
        models_from_pack(demo_pack, parse_boat(doc, "b.toml"))


def test_tws_the_pack_cannot_serve_is_refused(demo):
    _, boat, models = demo
    with pytest.raises(RangeError) as exc:
        check_tws(models, boat, [0.5])
    msg = str(exc.value)
    assert "TWS 0.5 kts is below what the pack can serve" in msg and "foil/daggerboard" in msg
    check_tws(models, boat, [6.0, 20.0])   # the demo range passes


def test_mirror_symmetric_tacks_give_identical_results(demo):
    _, boat, models = demo
    a = solve(models, boat, Condition(10.0, "upwind", twa_deg=60.0, side=1), starts=3)
    b = solve(models, boat, Condition(10.0, "upwind", twa_deg=60.0, side=-1), starts=3)
    assert a["feasible"] and b["feasible"]
    for key in VARIABLES + ("vmg_mps", "awa_deg", "heeling_moment_nm", "buoyancy_m3"):
        assert b[key] == pytest.approx(a[key], rel=1e-9, abs=1e-9), key


def test_cli_end_to_end_is_reproducible_and_satisfies_its_constraints(demo, demo_path, tmp_path, capsys):
    import pyarrow.parquet as pq

    from coefpack.pipeline.cli import main

    pack, boat, models = demo
    args = ["vpp", str(demo_path), "--boat", str(default_boat_path()), "--tws-kts", "8", "14",
            "--twa-deg", "50", "75", "--starts", "4"]
    assert main(args + ["--out", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert "twist fixed at 0 deg" in capsys.readouterr().out      # this pack has no twist rates
    assert main(args + ["--out", str(tmp_path / "b"), "--workers", "1"]) == 0
    for name in ("polar.csv", "polar.parquet", "polar.png"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    rows = pq.read_table(tmp_path / "a" / "polar.parquet").to_pylist()
    assert [(r["tws_kts"], r["twa_deg"]) for r in rows] == [(8.0, 50.0), (8.0, 75.0), (14.0, 50.0), (14.0, 75.0)]
    mg = boat.mass_kg * boat.g_mps2
    for r in rows:
        assert r["converged"] and r["feasible"]
        # re-evaluate the reported state: residuals within the stated tolerance, heeling <= righting
        x = {k: np.array([r[k]]) for k in VARIABLES + ("twa_deg",)}
        out = physics.evaluate(models, boat, r["sail_set"], r["tws_kts"] * 1852 / 3600, r["side"], x)
        for k in ("res_fx_n", "res_fy_n", "res_fz_n", "res_my_nm"):
            assert abs(out[k][0]) <= boat.tolerance * mg, k
        assert out["heeling_moment_nm"][0] <= out["righting_moment_max_nm"][0] + boat.tolerance * mg
        # every model input inside the pack's validity box: the readers refuse otherwise
        pack.aero(r["sail_set"]).sailed(out["awa_deg"], r["flat"], r["twist_deg"] if not r["twist_fixed"] else 0.0)
        for key, foil in (("board_lee", "daggerboard"), ("board_wind", "daggerboard"),
                          ("rudder_lee", "rudder"), ("rudder_wind", "rudder")):
            pitch = r[f"pitch_{key}_deg"]
            fly = np.clip(out[f"fly_{key}_mm"], *models.daggerboard.ranges["fly_mm"])  # within 1e-6 mm
            assert abs(fly[0] - out[f"fly_{key}_mm"][0]) < 1e-3
            pack.foil(foil).force_areas(r["u_mps"], out[f"leeway_{key}_deg"], pitch, fly)
    # light air at 50 deg sails in the water, and the boat is faster across the wind than upwind
    speed = {(r["tws_kts"], r["twa_deg"]): r for r in rows}
    assert not speed[(8.0, 50.0)]["flying"] or speed[(8.0, 50.0)]["u_kts"] > 8.0
    assert speed[(14.0, 75.0)]["u_kts"] > speed[(14.0, 50.0)]["u_kts"] > 0


def test_same_pack_twice_changes_vmg_by_nothing(demo):
    from coefpack.vpp.compare import vmg_change

    pack, boat, _ = demo
    rows = vmg_change(pack, pack, boat, [12.0], starts=2, workers=1)
    assert [r["direction"] for r in rows] == ["upwind", "downwind"]
    for r in rows:
        assert r["feasible_a"] and r["vmg_a_kts"] > 0
        assert r["change_kts"] == 0.0 and r["vmg_a_kts"] == r["vmg_b_kts"]


def test_cli_bad_boat_file_exits_1_with_one_line(demo_path, tmp_path, capsys):
    from coefpack.pipeline.cli import main

    bad = tmp_path / "boat.toml"
    bad.write_text(default_boat_path().read_text().replace("[mass]", "[mass]\nballast_kg = 5.0"))
    rc = main(["vpp", str(demo_path), "--boat", str(bad), "--tws-kts", "10", "--vmg", "--out", str(tmp_path)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and "mass.ballast_kg" in err[0] and str(bad) in err[0]


def test_dask_scheduler_gives_the_same_polar(demo_path, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    from coefpack.pipeline.cli import main

    args = ["vpp", str(demo_path), "--boat", str(default_boat_path()), "--tws-kts", "10", "--twa-deg", "60",
            "--starts", "2"]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        assert main(args + ["--out", str(tmp_path / "dask"), "--scheduler", cluster.scheduler_address]) == 0
    assert main(args + ["--out", str(tmp_path / "local"), "--workers", "1"]) == 0
    assert (tmp_path / "dask" / "polar.csv").read_bytes() == (tmp_path / "local" / "polar.csv").read_bytes()


@pytest.mark.parametrize("side", [1, -1])
def test_apparent_wind_is_the_vector_triangle_in_the_plane_normal_to_the_mast(side):
    # Hand-computed eq. 14: boat at U along X, true wind from TWA off the heading (no leeway here),
    # resolved in the heeled body frame; AWA and AWS taken normal to the mast (cross part x cos heel).
    from coefpack.vpp import physics
    from coefpack.vpp.boat import VARIABLES

    boat, models = analytic_boat(), analytic_models(drive_n=200.0, side_n=100.0, height_m=5.0, k=5.0)
    twa = np.array([40.0, 90.0, 140.0, 40.0])
    u = np.array([3.0, 6.0, 9.0, 3.0])
    heel = np.array([0.0, 0.0, 0.0, 20.0])
    x = {k: np.zeros(4) for k in VARIABLES} | {"twa_deg": twa, "u_mps": u, "heel_deg": heel,
                                               "flat": np.ones(4)}
    out = physics.evaluate(models, boat, "upwind", 5.0, side, x)
    w = out["tws_sail_mps"]
    along = w * np.cos(np.radians(twa)) + u            # head wind component seen on board
    cross = w * np.sin(np.radians(twa)) * np.cos(np.radians(heel))
    np.testing.assert_allclose(out["awa_deg"], np.degrees(np.arctan2(cross, along)), rtol=1e-12)
    np.testing.assert_allclose(out["aws_mps"], np.hypot(cross, along), rtol=1e-12)


@pytest.mark.parametrize("argv,message", [
    (["--tws-kts", "10", "--twa-deg", "0"], "--twa-deg: must lie in (0, 180], not 0"),
    (["--tws-kts", "10", "--twa-deg", "nan"], "--twa-deg: must be finite, not nan"),
    (["--tws-kts", "-3", "--vmg"], "--tws-kts: must lie in (0, 100], not -3"),
])
def test_head_to_wind_calm_and_non_finite_arguments_are_usage_errors(capsys, tmp_path, argv, message):
    from coefpack.pipeline.cli import main

    with pytest.raises(SystemExit) as exit_info:
        main(["vpp", str(tmp_path), "--boat", str(default_boat_path()), "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
