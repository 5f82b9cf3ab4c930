"""coefpack.panel geometry: sections, twist (linear vs ruled), meshes, and bad geometry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coefpack.panel import forces, geometry, mesh
from coefpack.panel.solver import OnsetFlow
from coefpack.pipeline.errors import DataError

DEMO = Path(__file__).resolve().parents[1] / "raw_data" / "nacra17-demo" / "geometry"
HEADER = "surface,x_le_m,y_le_m,z_le_m,x_te_m,y_te_m,z_te_m,camber\n"


def write(tmp_path, rows, name="sailplan.csv"):
    path = tmp_path / name
    path.write_text("# test sail plan\n" + HEADER + "".join(r + "\n" for r in rows), encoding="utf-8")
    return path


def chord_angle_deg(chord_vec):
    """Sheeting angle of a chord vector in the horizontal plane (deg, 0 along -x, + to port)."""
    return np.degrees(np.arctan2(chord_vec[..., 1], -chord_vec[..., 0]))


def tapered_sail():
    le = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 8.0]])
    te = np.array([[-3.0, 0.0, 0.0], [-0.6, 0.0, 8.0]])
    return geometry.Sections("<sail>", (geometry.make_surface("main", le, te, [0.0, 0.0], "<sail>"),))


# --------------------------------------------------------------------------- #
# Twist
# --------------------------------------------------------------------------- #
def test_twist_is_linear_in_incidence_even_on_a_raked_luff():
    sec = geometry.read_sections_csv(DEMO / "sailplan.csv")       # the jib's luff is raked 15 deg
    t = 12.0
    before = geometry.build_lattice(sec, 2, 16)
    after = geometry.build_lattice(geometry.twisted(sec, t), 2, 16)
    for name in ("main", "jib"):
        a = before.station_incidence[name]
        b = after.station_incidence[name]
        lost = chord_angle_deg(b["chord_vec_m"]) - chord_angle_deg(a["chord_vec_m"])
        z = a["le_m"][:, 2]
        eta = (z - z[0]) / (z[-1] - z[0])
        np.testing.assert_allclose(lost, t * eta, atol=1e-9)
        np.testing.assert_allclose(b["chord_vec_m"][:, 2], 0.0, atol=1e-12)   # sections stay level
        np.testing.assert_allclose(b["le_m"], a["le_m"], atol=1e-12)          # rotated about the LE


def test_ruled_surface_lags_the_linear_twist():
    sail = geometry.twisted(tapered_sail(), 20.0)
    linear = geometry.build_lattice(sail, 1, 2).station_incidence["main"]
    ruled = geometry.build_lattice(sail, 1, 2, interpolation="ruled").station_incidence["main"]
    # Half-way up: linear gives exactly half the twist; the ruled surface's chord is the mean of
    # the foot (3 m, untwisted) and head (0.6 m, 20 deg) chords, angle atan(0.3 sin20 / (1.5 + 0.3 cos20)).
    assert chord_angle_deg(linear["chord_vec_m"][1]) == pytest.approx(10.0, abs=1e-9)
    s, c = np.sin(np.radians(20.0)), np.cos(np.radians(20.0))
    expected = np.degrees(np.arctan2(0.3 * s, 1.5 + 0.3 * c))
    assert chord_angle_deg(ruled["chord_vec_m"][1]) == pytest.approx(expected, abs=1e-9)
    assert expected < 4.0


def test_ruled_and_linear_twist_give_different_twist_rates():
    twist = np.array([0.0, 10.0, 20.0])
    rates = {}
    for interp in ("linear", "ruled"):
        cdi = [forces.run_case(geometry.twisted(tapered_sail(), t), OnsetFlow(awa_deg=8.0), mirror_z_m=0.0,
                               n_chord=4, n_span=12, cl_target=0.5, interpolation=interp).result.cdi
               for t in twist]
        rates[interp] = np.polyfit(twist, cdi, 1)[0]
    # Observed: 6.2e-4 (linear) vs 3.2e-4 (ruled) per degree on this 5:1 tapered sail.
    assert rates["ruled"] < 0.75 * rates["linear"]


# --------------------------------------------------------------------------- #
# Reading sections, bad geometry
# --------------------------------------------------------------------------- #
def test_reads_demo_sections_with_lines():
    sec = geometry.read_sections_csv(DEMO / "sailplan.csv")
    assert [s.name for s in sec.surfaces] == ["main", "jib"]
    main = sec.surface("main")
    assert main.lines[0] == 4 and len(main.chord_m) == 8
    assert main.chord_m[0] == pytest.approx(np.hypot(2.49962, 0.043631))


def test_sections_in_millimetres_are_converted(tmp_path):
    path = tmp_path / "mm.csv"
    path.write_text("surface,x_le_mm,y_le_mm,z_le_mm,x_te_mm,y_te_mm,z_te_mm\n"
                    "main,0,0,1000,-2000,0,1000\nmain,0,0,5000,-1000,0,5000\n", encoding="utf-8")
    sec = geometry.read_sections_csv(path)
    np.testing.assert_allclose(sec.surfaces[0].chord_m, [2.0, 1.0])


def test_a_column_named_twice_is_refused_with_its_line(tmp_path):
    path = tmp_path / "twice.csv"
    path.write_text("# sail plan\nsurface,x_le_m,y_le_m,z_le_m,x_te_m,y_te_m,z_te_m,z_le_m\n"
                    "main,0,0,1,-2,0,1,1\nmain,0,0,5,-1,0,5,5\n", encoding="utf-8")
    with pytest.raises(DataError, match=r"twice.csv, line 2, column 'z_le_m': this column is named twice"):
        geometry.read_sections_csv(path)


@pytest.mark.parametrize("rows, line, message", [
    (["main,0,0,1,-2,0,1,0", "main,0,0,5,-1,0,5,0", "main,0,0,3,-1,0,3,0"], 5, "ordered foot to head"),
    (["main,0,0,1,-2,0,1,0", "main,0,0,3,0,0,3,0", "main,0,0,5,-1,0,5,0"], 4, "zero chord"),
    (["main,0,0,1,-2,0,1,0", "jib,1,0,1,0,0,1,0", "jib,1,0,4,0.5,0,4,0"], 3, "at least two"),
    (["main,0,0,1,-2,0,1,0", "main,0,0,5,-1,0,5,abc"], 4, "not a number"),
    (["main,0,0,1,-2,0,1,0", "main,0,0,5,-1,0,5,0.7"], 4, "not a camber ratio"),
])
def test_bad_sections_name_file_and_line(tmp_path, rows, line, message):
    path = write(tmp_path, rows)
    with pytest.raises(DataError, match=message) as err:
        geometry.read_sections_csv(path)
    assert err.value.path == str(path)
    assert err.value.line == line


def test_missing_column_is_named(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("surface,x_le_m,y_le_m,z_le_m,x_te_m,y_te_m\nmain,0,0,1,-2,0\n", encoding="utf-8")
    with pytest.raises(DataError, match="z_te_m"):
        geometry.read_sections_csv(path)


def test_intersecting_surfaces_are_refused(tmp_path):
    # A jib sheeted across the main's plane, its chord cutting through the main.
    path = write(tmp_path, ["main,0,0,1,-2.5,0,1,0", "main,0,0,8,-1,0,8,0",
                            "jib,-0.3,-0.5,2,-0.8,0.5,2,0", "jib,-0.3,-0.5,5,-0.8,0.5,5,0"])
    with pytest.raises(DataError, match="'jib' .* and 'main' .* intersect|'main' .* and 'jib' .* intersect") as err:
        geometry.build_lattice(geometry.read_sections_csv(path), 4, 8)
    assert err.value.line in (3, 5)


# --------------------------------------------------------------------------- #
# Meshes
# --------------------------------------------------------------------------- #
def test_mesh_slices_back_into_the_csv_sections():
    from_mesh = mesh.sections_from_mesh(DEMO / "sailplan.stl")
    from_csv = geometry.read_sections_csv(DEMO / "sailplan.csv")
    for a, b in zip(from_mesh.surfaces, from_csv.surfaces):
        assert a.name == b.name
        # The foot and head planes are moved 1e-6 of the height inwards.
        np.testing.assert_allclose(a.le_m, b.le_m, atol=2e-5)
        np.testing.assert_allclose(a.te_m, b.te_m, atol=2e-5)
        np.testing.assert_allclose(a.camber, b.camber, atol=1e-6)


def test_mesh_with_chosen_number_of_sections_gives_the_same_forces():
    sec = mesh.sections_from_mesh(DEMO / "sailplan.stl", n_sections=12)
    assert [len(s.chord_m) for s in sec.surfaces] == [12, 12]
    ref = geometry.read_sections_csv(DEMO / "sailplan.csv")
    a, b = (forces.run_case(s, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, n_chord=4, n_span=12).result
            for s in (sec, ref))
    # The STL is ruled between its sections, the CSV is linear in twist: close, not equal.
    assert a.cl == pytest.approx(b.cl, rel=0.01)


def test_mesh_that_slices_into_nothing(tmp_path):
    import trimesh

    flat = trimesh.Trimesh(vertices=[[0, 0, 1], [-2, 0, 1], [-2, 1, 1], [0, 1, 1]], faces=[[0, 1, 2], [0, 2, 3]])
    path = tmp_path / "flat.stl"
    flat.export(str(path))
    with pytest.raises(DataError, match="slices into 0 horizontal section"):
        mesh.sections_from_mesh(path)
    empty = tmp_path / "empty.stl"
    empty.write_text("solid empty\nendsolid empty\n", encoding="ascii")
    with pytest.raises(DataError, match="no triangles|cannot read"):
        mesh.sections_from_mesh(empty)


def test_export_lattice_and_wake(tmp_path):
    import trimesh

    sec = geometry.read_sections_csv(DEMO / "sailplan.csv")
    case = forces.run_case(sec, OnsetFlow(awa_deg=25.0), mirror_z_m=0.0, n_chord=3, n_span=8)
    lat = case.solver.lattice
    path = mesh.export_mesh(lat, tmp_path / "rig.ply", case.solver.leg_dir, wake_length_m=20.0)
    back = trimesh.load(str(path), process=False)
    n_panels, n_wake = lat.n_panels, 2 * lat.n_span
    assert len(back.faces) == 2 * (n_panels + n_wake)
    np.testing.assert_allclose(back.vertices[: lat.grid_m[0].size // 3], lat.grid_m[0].reshape(-1, 3), atol=1e-6)
    # The wake ends 20 m downstream of the trailing edge, along the onset flow.
    far = back.vertices[-(lat.n_span + 1):]
    np.testing.assert_allclose(far - lat.grid_m[1][-1], 20.0 * case.flow.direction(lat.grid_m[1][-1]), atol=1e-5)
    again = mesh.export_mesh(lat, tmp_path / "rig2.ply", case.solver.leg_dir, wake_length_m=20.0)
    assert again.read_bytes() == path.read_bytes()
