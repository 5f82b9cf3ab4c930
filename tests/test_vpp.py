"""The compact VPP (vpp/): closed-form equilibria, invariants, bad input, and one run on the demo pack.

Closed-form cases use tiny analytic models handed in through the protocols of
``coefpack.vpp.models`` so that the truth is exact; the demo pack is built
once per module into a temporary folder.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest

from coefpack.vpp import physics
from coefpack.vpp.boat import VARIABLES, default_boat_path, load_boat, parse_boat
from coefpack.vpp.errors import BoatFileError, ModelNeededError, RangeError
from coefpack.vpp.models import Models, PackSails, dls_axes, models_from_pack, twist_rates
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

    def applied_twist(self, awa_deg, flat, twist_deg):
        return np.zeros(np.size(awa_deg))

    def wrench(self, awa_deg, aws_mps, flat, twist_deg, *, extrapolate=False):
        fl = np.asarray(np.broadcast_arrays(awa_deg, flat)[1], float).ravel()
        f = np.stack([self.drive * fl, self.side * fl, 0.0 * fl], -1)
        m = np.stack([-self.h * f[:, 1], self.h * f[:, 0], 0.0 * fl], -1)   # (0, 0, h) x F
        return f, m


class CoefficientSail(ConstSail):
    """Constant ``cl``, ``cd`` in the apparent-wind axes: forces ``q A (cd D + cl L)`` acting ``h`` up."""

    def __init__(self, cl, cd, area_m2, height_m, rho_air_kgm3=1.25):
        self.cl, self.cd, self.area, self.h, self.rho = cl, cd, area_m2, height_m, rho_air_kgm3

    def wrench(self, awa_deg, aws_mps, flat, twist_deg, *, extrapolate=False):
        awa, aws, fl = (np.asarray(v, float).ravel() for v in np.broadcast_arrays(awa_deg, aws_mps, flat))
        d, l_, _ = dls_axes(awa)
        f = (0.5 * self.rho * aws**2 * self.area)[:, None] * (self.cd * d + (self.cl * fl)[:, None] * l_)
        return f, np.stack([-self.h * f[:, 1], self.h * f[:, 0], 0.0 * awa], -1)


class AnalyticFoil:
    """Lift ``(c_pitch pitch + c_leeway leeway) u^2`` (N, to windward), drag ``c_drag u^2`` and a
    heave-stable vertical force ``c_z u^2 (1 - fly_mm / fly0_mm)``."""

    ranges = {"u_mps": (0.01, 100.0), "leeway_deg": (-10.0, 10.0), "pitch_deg": (-20.0, 20.0),
              "fly_mm": (-5000.0, 5000.0)}

    def __init__(self, name, *, c_pitch=0.0, c_leeway=0.0, c_drag=0.0, c_z=0.0, fly0_mm=1000.0):
        self.name, self.c_p, self.c_l, self.c_d, self.c_z, self.fly0 = name, c_pitch, c_leeway, c_drag, c_z, fly0_mm

    def forces(self, u_mps, leeway_deg, pitch_deg, fly_mm, *, extrapolate=False):
        u, lw, p, fly = (np.asarray(v, float).ravel() for v in np.broadcast_arrays(u_mps, leeway_deg, pitch_deg, fly_mm))
        return ((self.c_p * p + self.c_l * lw) * u**2, self.c_d * u**2, self.c_z * u**2 * (1.0 - fly / self.fly0))


def PitchFoil(name, c):  # noqa: N802 - a foil of lift c pitch u^2, nothing else
    return AnalyticFoil(name, c_pitch=c)


class QuadraticHull:
    """Resistance ``k u^2`` while the hull is wet."""

    name = "hull"
    ranges = {"u_mps": (0.0, 100.0), "buoyancy_m3": (0.0, 10.0)}

    def __init__(self, k):
        self.k = k

    def resistance(self, u_mps, buoyancy_m3, *, extrapolate=False):
        u, v = (np.asarray(x, float).ravel() for x in np.broadcast_arrays(u_mps, buoyancy_m3))
        return np.where(v > 0, self.k * u**2, 0.0)


def analytic_doc(**bounds):
    """The shipped boat file with everything at the origin's height and the foils' forces at ``x = 0``,
    so that moments are those of the sail only; both hulls on the centreline."""
    doc = tomllib.loads(default_boat_path().read_text())
    doc["rig"]["origin_m"] = [0.0, 0.0, 0.0]
    doc["hull"].update(x_m=0.0, y_m=0.0)
    for role in ("daggerboard", "rudder"):
        doc["foils"][role]["force_point_m"] = [0.0, 1.12, 0.0]
    doc["bounds"].update(leeway_deg=[0.0, 0.0], heel_deg=[0.0, 0.0], twist_deg=[0.0, 0.0], flat=[0.0, 1.0],
                         rudder_angle_deg=[0.0, 0.0], pitch_rudder_lee_deg=[0.0, 0.0],
                         pitch_rudder_wind_deg=[0.0, 0.0], crew_x_m=[-3.0, 3.0])
    doc["bounds"].update(bounds)
    doc["solver"].update(starts=4, maxiter=200)
    # Nothing here makes a yaw moment and the rudder angle is fixed: sum Mz = 0 would be a zero row.
    doc["equilibrium"] = {"yaw_balance": False}
    return doc


def analytic_boat(**bounds):
    return parse_boat(analytic_doc(**bounds), "analytic.toml")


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
    assert r["u_mps"] == pytest.approx(math.sqrt(200.0 / (2 * 5.0)), abs=1e-6)   # two wet hulls, k u^2 each
    assert r["flat"] == pytest.approx(1.0, abs=1e-6)         # nothing to depower for (interior point: 1e-8 inside)
    assert r["twist_fixed"] and r["twist_deg"] == 0.0


def test_heeling_above_the_crew_at_full_trapeze_depowers_exactly_enough():
    boat = analytic_boat()
    f, s, h, k = 200.0, 1000.0, 5.0, 5.0
    m_r = boat.g_mps2 * boat.crew_kg * boat.bounds["crew_y_m"][1]      # heel fixed at 0, crew fully out
    assert s * h > m_r                                                    # full power would capsize
    r = solve(analytic_models(f, s, h, k), boat, Condition(10.0, "upwind", twa_deg=60.0))
    flat = m_r / (s * h)
    assert r["feasible"] and r["converged"]
    assert r["flat"] == pytest.approx(flat, abs=1e-6)
    assert r["crew_y_m"] == pytest.approx(boat.bounds["crew_y_m"][1], abs=1e-6)
    assert r["heeling_moment_nm"] == pytest.approx(m_r, abs=1e-3)
    assert r["u_mps"] == pytest.approx(math.sqrt(f * flat / (2 * k)), abs=1e-6)


# Geometry of the closed-form boats below: sail at x_s, leeward board at x_b, rudders at x_r (all at z = 0).
X_SAIL, X_BOARD, X_RUDDER = 0.5, 1.0, -2.0


def closed_form_boat(**bounds):
    doc = analytic_doc(**({"rudder_angle_deg": [-3.0, 3.0], "pitch_board_wind_deg": [0.0, 0.0], "flat": [1.0, 1.0]}
                          | bounds))
    doc["equilibrium"]["yaw_balance"] = True
    doc["rig"]["origin_m"] = [X_SAIL, 0.0, 0.0]
    doc["hull"].update(x_m=0.0, y_m=1.0)
    doc["mass"]["cg_z_m"] = 0.0
    doc["foils"]["daggerboard"]["force_point_m"] = [X_BOARD, 1.12, 0.0]
    doc["foils"]["rudder"]["force_point_m"] = [X_RUDDER, 1.12, 0.0]
    doc["foils"]["daggerboard"]["origin_m"][2] = doc["foils"]["rudder"]["origin_m"][2] = 0.0
    return parse_boat(doc, "closed-form.toml")


def side_force_shares(side_n):
    """Yaw balance ``x_s S = x_b L_b + x_r L_r`` with ``L_b + L_r = S`` (eq. 22, sum Fy = sum Mz = 0)."""
    rudder = side_n * (X_SAIL - X_BOARD) / (X_RUDDER - X_BOARD)
    return side_n - rudder, rudder


@pytest.mark.parametrize("side", [1, -1])
def test_displacement_equilibrium_in_closed_form_roll_and_yaw_included(side):
    # Two wet hulls (k u^2 each, V(d) of each carrying half the weight), heel 0; the board's pitch
    # and the rudder angle share the side force so that yaw balances, the crew balances roll and pitch.
    f, s, h, k, c_b, c_r = 200.0, 300.0, 2.0, 5.0, 5.0, 1.0
    boat = closed_form_boat()
    models = Models({"upwind": ConstSail(f, s, h)}, AnalyticFoil("foil/board", c_pitch=c_b),
                    AnalyticFoil("foil/rudder", c_leeway=c_r), QuadraticHull(k))
    r = solve(models, boat, Condition(10.0, "upwind", twa_deg=60.0, side=side, mode="displacement"))
    g, u2 = boat.g_mps2, f / (2 * k)
    board, rudder = side_force_shares(s)
    volume = boat.mass_kg / (2 * boat.rho_water_kgm3)
    draft = boat.hull_reference_draft_m * (volume / boat.hull_reference_volume_m3) ** (1 / boat.hull_draft_exponent)
    assert r["feasible"] and r["converged"] and r["mode"] == "displacement"
    assert r["u_mps"] == pytest.approx(math.sqrt(u2), abs=1e-6)
    assert r["fly_m"] == pytest.approx(-draft, abs=1e-6)
    assert r["buoyancy_lee_m3"] == pytest.approx(volume, rel=1e-6) and r["buoyancy_wind_m3"] == pytest.approx(volume, rel=1e-6)
    assert r["pitch_board_lee_deg"] == pytest.approx(board / (c_b * u2), abs=1e-5)
    assert r["rudder_angle_deg"] == pytest.approx(rudder / (2 * c_r * u2), abs=1e-5)     # two rudders
    assert r["crew_y_m"] == pytest.approx(h * s / (boat.crew_kg * g), abs=1e-5)
    assert r["crew_x_m"] == pytest.approx(-(h * f + boat.light_ship_kg * g * boat.light_ship_x_m)
                                          / (boat.crew_kg * g), abs=1e-5)


@pytest.mark.parametrize("side", [1, -1])
def test_foiling_equilibrium_in_closed_form_roll_and_yaw_included(side):
    # Hulls dry; four foils of drag c_d u^2; both boards lift c_z u^2 (1 - fly/fly0) vertically.
    f, s, h, c_d, c_b, c_r, fly0 = 300.0, 400.0, 2.0, 1.0, 5.0, 1.0, 1000.0
    boat = closed_form_boat()
    g, u2 = boat.g_mps2, f / (4 * c_d)
    c_z = boat.mass_kg * g / u2          # the boards carry the weight at half of fly0
    models = Models({"upwind": ConstSail(f, s, h)},
                    AnalyticFoil("foil/board", c_pitch=c_b, c_drag=c_d, c_z=c_z, fly0_mm=fly0),
                    AnalyticFoil("foil/rudder", c_leeway=c_r, c_drag=c_d), QuadraticHull(50.0))
    r = solve(models, boat, Condition(10.0, "upwind", twa_deg=60.0, side=side, mode="flying"))
    board, rudder = side_force_shares(s)
    assert r["feasible"] and r["converged"] and r["flying"] and r["buoyancy_m3"] == 0.0
    assert r["u_mps"] == pytest.approx(math.sqrt(u2), abs=1e-6)
    assert 1000.0 * r["fly_m"] == pytest.approx(fly0 * (1 - boat.mass_kg * g / (2 * c_z * u2)), abs=1e-3)
    assert r["pitch_board_lee_deg"] == pytest.approx(board / (c_b * u2), abs=1e-5)
    assert r["rudder_angle_deg"] == pytest.approx(rudder / (2 * c_r * u2), abs=1e-5)
    assert r["crew_y_m"] == pytest.approx(h * s / (boat.crew_kg * g), abs=1e-5)
    assert r["crew_x_m"] == pytest.approx((X_BOARD * boat.mass_kg * g - h * f - boat.light_ship_kg * g
                                           * boat.light_ship_x_m) / (boat.crew_kg * g), abs=1e-5)


def test_without_yaw_balance_the_yaw_moment_is_only_reported():
    # seed 000's variant (rudder angle at 0, yaw left to mast rake): the board carries all the side
    # force and the yaw moment (x_s - x_b) S is reported, not balanced; with the balance it is 0.
    f, s, h, c_b, c_r = 200.0, 300.0, 2.0, 5.0, 1.0
    models = Models({"upwind": ConstSail(f, s, h)}, AnalyticFoil("foil/board", c_pitch=c_b),
                    AnalyticFoil("foil/rudder", c_leeway=c_r), QuadraticHull(5.0))
    cond = Condition(10.0, "upwind", twa_deg=60.0, mode="displacement")
    seed_variant = closed_form_boat(rudder_angle_deg=[0.0, 0.0]).with_changes(yaw_balance=False)
    r = solve(models, seed_variant, cond)
    assert r["feasible"] and not r["yaw_balance"] and r["rudder_angle_deg"] == 0.0
    assert r["res_mz_nm"] == pytest.approx((X_SAIL - X_BOARD) * s, abs=1e-3)
    balanced = solve(models, closed_form_boat(), cond)
    assert balanced["feasible"] and balanced["yaw_balance"]
    assert abs(balanced["res_mz_nm"]) <= balanced["tolerance"] * seed_variant.mass_kg * seed_variant.g_mps2


def test_vmg_of_a_boat_without_limits_grows_in_proportion_to_tws():
    # Every force is quadratic in speed and nothing limits the boat, so the equilibria are similar:
    # U / TWS and the VMG-optimal TWA do not depend on TWS, and VMG grows monotonically (linearly).
    big = [-50.0, 50.0]
    doc = analytic_doc(flat=[1.0, 1.0], crew_y_m=big, crew_x_m=big, pitch_board_lee_deg=[-20.0, 20.0],
                       pitch_board_wind_deg=[0.0, 0.0], u_mps=[0.5, 100.0], rudder_angle_deg=[-3.0, 3.0])
    doc["equilibrium"]["yaw_balance"] = True
    doc["foils"]["daggerboard"]["force_point_m"] = [X_BOARD, 1.12, 0.0]
    doc["rig"]["origin_m"] = [X_BOARD, 0.0, 0.0]     # sail over the board: no yaw for the rudder to balance
    boat = parse_boat(doc, "unlimited.toml")
    sail = CoefficientSail(cl=1.2, cd=0.15, area_m2=16.8, height_m=4.0)
    models = Models({"upwind": sail, "downwind": sail}, AnalyticFoil("foil/board", c_pitch=50.0),
                    AnalyticFoil("foil/rudder", c_leeway=1.0), QuadraticHull(5.0))
    vmg = {}
    for direction, rng in ((1, (30.0, 80.0)), (-1, (100.0, 170.0))):
        for tws in (4.0, 8.0, 12.0):
            r = solve(models, boat, Condition(tws, "upwind", twa_range_deg=rng, direction=direction), starts=4)
            assert r["feasible"] and r["converged"]
            vmg[direction, tws] = direction * r["vmg_kts"]
        ratios = [vmg[direction, t] / t for t in (4.0, 8.0, 12.0)]
        assert vmg[direction, 4.0] < vmg[direction, 8.0] < vmg[direction, 12.0]
        assert ratios == pytest.approx([ratios[0]] * 3, rel=1e-4)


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


class RangedTwistAero:
    """A reader double whose twist rates hold for AWA 15-60 deg only: it flags twisted points outside."""

    name, has_twist_rates, effective_span_m, ce = "aero/test", True, 3.0, 0.3
    dcd_dtwist_per_deg, dvce_dtwist_per_deg = 1.7e-3, -2.4e-3

    class validity:  # noqa: N801 - the reader's Validity box
        names, lower, upper = ("awa_deg",), (10.0,), (170.0,)

    def sailed(self, awa_deg, flat, twist_deg, *, extrapolate=False):
        from coefpack.pipeline.pack.numerics import Evaluation, OutOfRangeError

        awa, fl, tw = np.broadcast_arrays(*(np.asarray(v, float) for v in (awa_deg, flat, twist_deg)))
        flags = (awa < 10) | (awa > 170) | ((tw != 0) & ((awa < 15) | (awa > 60)))
        if flags.any() and not extrapolate:
            raise OutOfRangeError("outside")
        return Evaluation({k: np.ones_like(awa) for k in ("cl", "cd", "cs", "ml", "md", "ms")}, flags)


def test_twist_acts_only_where_the_readers_rates_hold_and_never_as_drive():
    awa = np.array([12.0, 30.0, 59.0, 75.0, 120.0, 30.0])
    tw = np.array([5.0, 5.0, 5.0, 5.0, 5.0, 0.0])
    # A reader that only flags: twist is held at 0 wherever it flags a twisted point.
    flags_only = PackSails(RangedTwistAero(), 1.25, 16.8, 9.86)
    assert flags_only.applied_twist(awa, np.ones(6), tw).tolist() == [0.0, 5.0, 5.0, 0.0, 0.0, 0.0]
    # A reader that says where (twist_validity): twist fades in over 1 deg inside the AWA range
    # and is clipped to the fitted twist range.
    aero = RangedTwistAero()
    aero.twist_validity = {"awa_deg": (15.0, 60.0), "twist_deg": (0.0, 4.0), "cl": (1.3, 1.7)}
    ranged = PackSails(aero, 1.25, 16.8, 9.86)
    got = ranged.applied_twist(np.array([14.9, 15.5, 30.0, 59.5, 60.5]), np.ones(5), np.full(5, 5.0))
    np.testing.assert_allclose(got, [0.0, 2.0, 4.0, 2.0, 0.0], atol=1e-12)
    # A drag increment that would push the boat is refused even where a reader accepts it:
    # a positive rate above AWA 90 deg, a negative one below.
    aero.twist_validity = {"awa_deg": (0.0, 180.0), "twist_deg": (0.0, 20.0), "cl": (1.3, 1.7)}
    aero.validity = type("Validity", (), {"names": ("awa_deg",), "lower": (10.0,), "upper": (170.0,)})
    assert PackSails(aero, 1.25, 16.8, 9.86).applied_twist(np.array([120.0]), np.ones(1), np.full(1, 5.0))[0] == 0.0
    aero.dcd_dtwist_per_deg = -1.0e-3
    assert PackSails(aero, 1.25, 16.8, 9.86).applied_twist(np.array([30.0]), np.ones(1), np.full(1, 5.0))[0] == 0.0


# --------------------------------------------------------------------------- #
# Boat file errors
# --------------------------------------------------------------------------- #
def _boat_doc():
    return tomllib.loads(default_boat_path().read_text())


@pytest.mark.parametrize("old, new, key, what", [
    ("crew_kg = 135.0", "crew_kg = 135.0\ncrew_weight_kg = 70.0", "mass.crew_weight_kg", "unknown key"),
    ("heel_deg = [-15.0, 10.0]", "heel_deg = [10.0, -15.0]", "bounds.heel_deg",
     "lower bound 10 is above upper bound -15"),
    ("crew_kg = 135.0", "crew_kg = -135.0", "mass.crew_kg", "less than or equal to the minimum of 0"),
    ("crew_kg = 135.0", 'crew_kg = "135"', "mass.crew_kg", "is not of type 'number'"),
    ("crew_kg = 135.0", "crew_kg = nan", "mass.crew_kg", "expected a finite number"),
    ("flat = [0.62, 1.0]", "flat = [0.62, 1.5]", "bounds.flat", "greater than the maximum of 1"),
    ("u_mps = [0.5, 20.0]", "u_mps = [0.5]", "bounds.u_mps", "is too short"),
    ('method = "SLSQP"', 'method = "Nelder-Mead"', "solver.method", "is not one of"),
    ("yaw_balance = true", "yaw_balance = 1", "equilibrium.yaw_balance", "is not of type 'boolean'"),
    ('model = "rudder"', 'model = "rudder"\nspan_m = 1.0', "foils.rudder.span_m", "unknown key"),
])
def test_bad_boat_file_names_file_line_and_key(tmp_path, old, new, key, what):
    text = default_boat_path().read_text()
    assert old in text
    p = tmp_path / "boat.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(BoatFileError) as exc:
        load_boat(p)
    msg, last = str(exc.value), new.splitlines()[-1]
    line = next(i for i, s in enumerate(p.read_text().splitlines(), start=1) if s.startswith(last))
    assert msg.startswith(f"{p}, line {line}, key '{key}': ") and what in msg, msg


def test_boat_file_toml_syntax_error_names_the_line(tmp_path):
    p = tmp_path / "boat.toml"
    p.write_text(default_boat_path().read_text().replace("crew_kg = 135.0", "crew_kg = = 135.0"))
    line = next(i for i, s in enumerate(p.read_text().splitlines(), start=1) if s.startswith("crew_kg"))
    with pytest.raises(BoatFileError, match=rf"^{re.escape(str(p))}, line {line}: not valid TOML"):
        load_boat(p)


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
    # Enough starts for both modes to find the global optimum: with 3 (one or two per mode) a tack
    # can stop in a local optimum of the other mode, 2.7 % slower, which is the search's limit, not symmetry's.
    a = solve(models, boat, Condition(10.0, "upwind", twa_deg=60.0, side=1), starts=8)
    b = solve(models, boat, Condition(10.0, "upwind", twa_deg=60.0, side=-1), starts=8)
    assert a["feasible"] and b["feasible"]
    assert b["u_mps"] == pytest.approx(a["u_mps"], rel=1e-9)
    # the optimizer's path mirrors up to rounding, which the flat directions of the optimum amplify
    for key in VARIABLES + ("vmg_mps", "awa_deg", "heeling_moment_nm", "buoyancy_m3", "res_mx_nm", "res_mz_nm"):
        assert b[key] == pytest.approx(a[key], rel=1e-5, abs=1e-5), key


def test_cli_end_to_end_is_reproducible_and_satisfies_its_constraints(demo, demo_path, tmp_path, capsys):
    import pyarrow.parquet as pq

    from coefpack.pipeline.cli import main

    pack, boat, models = demo
    args = ["vpp", str(demo_path), "--boat", str(default_boat_path()), "--tws-kts", "8", "10",
            "--twa-deg", "50", "75", "--starts", "4"]
    assert main(args + ["--out", str(tmp_path / "a"), "--workers", "2"]) == 0
    assert "twist fixed at 0 deg" in capsys.readouterr().out      # this pack has no twist rates
    assert main(args + ["--out", str(tmp_path / "b"), "--workers", "1"]) == 0
    for name in ("polar.csv", "polar.parquet", "polar.png"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    rows = pq.read_table(tmp_path / "a" / "polar.parquet").to_pylist()
    assert [(r["tws_kts"], r["twa_deg"]) for r in rows] == [(8.0, 50.0), (8.0, 75.0), (10.0, 50.0), (10.0, 75.0)]
    mg = boat.mass_kg * boat.g_mps2
    for r in rows:
        assert r["converged"] and r["feasible"]
        assert r["sail_set"] in boat.sails and r["mode"] == ("flying" if r["flying"] else "displacement")
        # re-evaluate the reported state: forces, roll, pitch and yaw balanced within the stated tolerance
        x = {k: np.array([r[k]]) for k in VARIABLES + ("twa_deg",)}
        out = physics.evaluate(models, boat, r["sail_set"], r["tws_kts"] * 1852 / 3600, r["side"], x)
        for k in ("res_fx_n", "res_fy_n", "res_fz_n", "res_mx_nm", "res_my_nm", "res_mz_nm"):
            assert abs(out[k][0]) <= boat.tolerance * mg, k
            assert r[k] == pytest.approx(out[k][0], abs=1e-9), k        # the table keeps every residual
        lo, hi = boat.bounds["crew_y_m"]
        assert lo <= r["crew_y_m"] <= hi and -boat.hull_y_m <= r["crew_y_m"]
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
    assert speed[(10.0, 75.0)]["u_kts"] > speed[(10.0, 50.0)]["u_kts"] > 0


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


def test_cli_polar_with_trust_constr_runs(demo_path, tmp_path, capsys):
    # The evaluation budget used to raise a private exception when trust-constr's last point was judged.
    import pyarrow.parquet as pq
    from coefpack.pipeline.cli import main

    # At 5 kts and TWA 40 the local solves run out of budget at a point outside the unit box.
    args = ["vpp", str(demo_path), "--boat", str(default_boat_path()), "--tws-kts", "5", "--twa-deg", "40",
            "--starts", "2", "--method", "trust-constr", "--workers", "1", "--out", str(tmp_path / "tc")]
    assert main(args) == 0
    assert "Traceback" not in capsys.readouterr().err
    rows = pq.read_table(tmp_path / "tc" / "polar.parquet").to_pylist()
    assert len(rows) == 1 and rows[0]["starts"] >= 1 and rows[0]["twa_deg"] == 40.0
    assert rows[0]["feasible"] or rows[0]["message"].startswith("no feasible equilibrium")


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


def test_polar_plot_keeps_its_marker_key_under_a_custom_title_and_marks_vmg_targets(monkeypatch, tmp_path):
    from coefpack.vpp import plots

    seen = {}

    def save(fig, path):
        ax = fig.axes[0]
        seen[path.name] = (ax.get_title(), [line.get_marker() for line in ax.get_lines()],
                           [a.get_ylabel() for a in fig.axes])
        return path

    monkeypatch.setattr(plots, "_save", save)
    base = {"objective": "speed", "feasible": True, "tws_kts": 10.0, "u_kts": 12.0, "flying": True,
            "limited_by": "", "flat": 1.0, "twist_deg": 0.0, "heel_deg": -3.0, "crew_y_m": 2.0,
            "rudder_angle_deg": 1.0}
    speed = [base | {"twa_deg": 60.0}, base | {"twa_deg": 90.0, "flying": False}]
    target = base | {"objective": "vmg", "twa_deg": 48.0, "direction": 1}
    plots.plot_polar(speed, tmp_path / "polar.png", title="My boat", vmg_records=[target])
    title, markers, _ = seen["polar.png"]
    assert title.splitlines() == ["My boat", "o flying; s hull in water; x at a model's validity bound; * VMG target"]
    assert markers.count("*") == 1
    plots.plot_trim_twa(speed, tmp_path / "trim_twa.png", title="My boat")
    assert [label.split(" ")[0] for label in seen["trim_twa.png"][2]] == ["flat", "twist", "heel", "crew", "rudder"]


@pytest.mark.parametrize("volume_m3, mode", [(0.0, "flying"), (3e-8, "flying"), (3e-7, "flying"),
                                             (3e-6, "displacement"), (1e-3, "displacement")])
def test_a_point_flies_while_its_hulls_displace_at_most_one_cubic_centimetre(demo, volume_m3, mode):
    """records.FLYING_VOLUME_M3: a hull touching the water by round-off (7.9e-29 m^3 was seen) is flying,
    and does not name its wet-speed limit (at 3e-8 m^3 that margin is below the 1e-6 that makes a bound
    active); a real immersion, however small, is displacement sailing. The fly height is bisected to
    the volume."""
    from coefpack.vpp.records import record
    from coefpack.vpp.solve import Problem

    _, boat, models = demo
    problem = Problem(models, boat, Condition(12.0, "upwind", twa_deg=60.0))
    z = np.full(len(problem.free), 0.5)
    i = problem.free.index("fly_m")

    def volume(fly):
        z[i] = fly
        return float(problem.evaluate_rows(z[None, :])["buoyancy_m3"][0])

    lo, hi = 0.0, 1.0              # fly_m at its lower bound immerses the hulls; at its upper they are dry
    assert volume(lo) > 1e-3 and volume(hi) == 0.0
    for _ in range(200):           # the highest fly height that still displaces volume_m3
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if volume(mid) > volume_m3 else (lo, mid)
    v = volume(hi)
    assert v <= volume_m3 and (volume_m3 == 0.0 or v >= 0.9 * volume_m3)
    rec = record(problem, z, feasible=False, converged=False, starts=1, n_ok=0, message="")
    assert rec["buoyancy_m3"] == v and rec["mode"] == mode and rec["flying"] == (mode == "flying")
    assert rec["speed_ratio"] == pytest.approx(rec["u_kts"] / 12.0, rel=1e-12)  # boat speed over TWS, in kts
    # and a hull that is not in the water by that threshold never names its wet-speed limit
    wet_limits = [s for s in record(problem, z, feasible=True, converged=True, starts=1, n_ok=1,
                                    message="")["limited_by"].split("; ") if "while wet" in s]
    if mode == "flying":
        assert wet_limits == []
