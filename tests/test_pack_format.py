"""docs/pack-format.md is enough to implement a reader: checked with code written from that page alone.

The evaluators below use only the page's formulas and numpy (no coefpack
numerics, no SciPy): tensor B-splines by the knot-interval rule and de Boor's
recurrence as the page states them, the foil's eq. 18-20, the hull's
log-drag-area, surface polynomials and RBF kernels, the aero curves. They must
reproduce the conformance vectors the reference reader writes to within the
vectors' own tolerance. The table content hash is recomputed from the page's
recipe. ``verify`` must refuse a pack whose vectors or model documents are
wrong, naming the file.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from coefpack import load_pack
from coefpack.pipeline.errors import PackError
from coefpack.pipeline.pack import conformance
from coefpack.pipeline.pack.verify import verify_folder
from coefpack.pipeline.pack.writer import assemble, manifest_for

RELEASE = Path(__file__).resolve().parents[1] / "fits" / "releases" / "nacra17-demo" / "1.0.0"


# ----------------------------------------------------------- from the page alone
def basis(x: float, t: list, k: int) -> tuple[int, list]:
    n = len(t) - k - 1
    j = min(max(sum(1 for v in t if v <= x) - 1, k), n - 1)   # the knot-interval rule
    N, left, right = [1.0] + [0.0] * k, [0.0] * (k + 1), [0.0] * (k + 1)
    for p in range(1, k + 1):
        left[p], right[p] = x - t[j + 1 - p], t[j + p] - x
        saved = 0.0
        for r in range(p):
            temp = N[r] / (right[r + 1] + left[p - r])
            N[r] = saved + right[r + 1] * temp
            saved = left[p - r] * temp
        N[p] = saved
    return j, N


def spline(doc: dict, x: list) -> np.ndarray:
    c = np.asarray(doc["coefficients"], float).reshape(doc["coefficient_shape"])
    spans = [basis(xi, t, k) for xi, t, k in zip(x, doc["knots"], doc["degrees"])]
    out = np.zeros(c.shape[-1])
    for idx in np.ndindex(*[k + 1 for k in doc["degrees"]]):
        w = np.prod([N[r] for (j, N), r in zip(spans, idx)])
        out += w * c[tuple(j - k + r for (j, _), k, r in zip(spans, doc["degrees"], idx))]
    return out


def hull(doc, u, V):
    q = spline(doc["spline"], [u, np.log(V)])[0]
    return {"resistance_n": 0.5 * doc["normalization"]["rho_water_kgm3"] * u * u * np.exp(q)}


def foil(doc, u, lw, pitch, fly):
    c = lambda n: doc["coefficients"][n]["estimate"]  # noqa: E731
    ref, out = doc["reference"], {}
    for q in ("al_m2", "ad_m2", "as_m2"):
        Q = doc["quantities"][q]
        bracket = sum(c(t["coefficient"]) * lw ** t["leeway_power"] * pitch ** t["pitch_power"] for t in Q["bracket"])
        out[q] = (bracket * (1 - c(Q["fly_coefficient"]) * fly / ref["fly_ref_mm"])
                  * (u / ref["u_ref_mps"]) ** c(Q["speed_exponent"]))
    return out


PHI = {"linear": lambda r: -r, "cubic": lambda r: r ** 3, "quintic": lambda r: -r ** 5,
       "thin_plate_spline": lambda r: r * r * np.log(r) if r > 0 else 0.0,
       "multiquadric": lambda r: -np.sqrt(r * r + 1), "inverse_multiquadric": lambda r: 1 / np.sqrt(r * r + 1),
       "inverse_quadratic": lambda r: 1 / (r * r + 1), "gaussian": lambda r: np.exp(-r * r)}


def monomials(u, exponents):
    return np.array([np.prod([ui ** e for ui, e in zip(u, row)]) for row in exponents])


def surface(doc, **x):
    pt = np.array([x[n] for n in doc["inputs"]])
    out = {o: 0.0 for o in doc["outputs"]}
    for part in doc["parts"]:
        d, m = len(pt), len(part["outputs"])
        u = (pt - np.asarray(part["input_offset"])) / np.asarray(part["input_scale"])
        if part["form"] == "polynomial":
            e = np.asarray(part["exponents"]).reshape(-1, d)
            v = monomials(u, e) @ np.asarray(part["coefficients"]).reshape(len(e), m)
        elif part["form"] == "rbf":
            eps = part["epsilon"]
            centers = np.asarray(part["centers"]).reshape(-1, d)
            phi = np.array([PHI[part["kernel"]](np.linalg.norm(eps * u - eps * cj)) for cj in centers])
            h = (u - np.asarray(part["tail_shift"])) / np.asarray(part["tail_scale"])
            e = np.asarray(part["tail_exponents"]).reshape(-1, d)
            v = (phi @ np.asarray(part["weights"]).reshape(len(centers), m)
                 + monomials(h, e) @ np.asarray(part["tail_coefficients"]).reshape(len(e), m))
        else:
            pytest.skip(f"the demo surface has no {part['form']} part")
        for o, value in zip(part["outputs"], v):
            out[o] += part.get("weight", 1.0) * value
    return out


def aero(doc, awa):
    out = {c: spline(doc["curves"][c], [awa])[0] for c in ("cl", "cd", "ml", "md", "ms")}
    out["cs"] = doc["cs"]["value"]
    out["vce"] = doc["vce"]["scale"] * out["md"] / out["cl"]
    return out


def sailed(doc, awa, flat, twist_deg):
    assert twist_deg == 0.0  # the vectors hold twist at 0, which every sail set accepts
    tunnel = aero(doc, awa)
    out = {c: flat * tunnel[c] for c in ("cl", "cs", "ml", "md", "ms")}
    out["cd"] = tunnel["cd"] - doc["effective_span"]["ce"] * tunnel["cl"] ** 2 * (1 - flat ** 2)
    return out | {"vce": tunnel["vce"], "dz_ce_m": 0.0}


EVALUATE = {("aero", "sailed"): lambda d, x: sailed(d, x["awa_deg"], x["flat"], x["twist_deg"]),
            ("hull", "resistance_n"): lambda d, x: hull(d, x["u_mps"], x["buoyancy_m3"]),
            ("foil", "force_areas"): lambda d, x: foil(d, x["u_mps"], x["leeway_deg"], x["pitch_deg"], x["fly_mm"]),
            ("surface", "predict"): lambda d, x: surface(d, **x),
            ("aero", "coefficients"): lambda d, x: aero(d, x["awa_deg"])}


# ----------------------------------------------------------------- the checks
@pytest.fixture(scope="module")
def pack_with_vectors(tmp_path_factory):
    """The committed demo release with the conformance files the writer now adds, re-manifested."""
    pack = load_pack(RELEASE)
    models = {k: (pack.entry(k), pack.document(k)) for k in pack.models}
    files = {n: b for n, b in pack._files.items() if n != "manifest.json"}
    files.update({n: (json.dumps(d, sort_keys=True, indent=1) + "\n").encode()
                  for n, d in conformance.vector_files(models).items()})
    files["manifest.json"] = manifest_for(files)
    folder = tmp_path_factory.mktemp("pack") / "demo"
    for name, data in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_bytes(data)
    return folder


@pytest.mark.parametrize("key", ["hull", "foil/rudder", "foil/daggerboard", "surface/bem-sails",
                                 "aero/upwind", "aero/downwind"])
def test_an_implementation_from_the_page_alone_meets_the_conformance_vectors(pack_with_vectors, key):
    pack = load_pack(pack_with_vectors)
    doc = pack.document(key)
    vectors = json.loads(pack._files[f"conformance/{key.replace('/', '-')}.json"])
    cases = [c for c in vectors["cases"] if (vectors["family"], c["method"]) in EVALUATE]
    assert cases and all(len(next(iter(c["inputs"].values()))) == conformance.N_POINTS for c in cases)
    for case in cases:
        for i in range(conformance.N_POINTS):
            x = {n: v[i] for n, v in case["inputs"].items()} | case.get("fixed_inputs", {})
            got = EVALUATE[vectors["family"], case["method"]](doc, x)
            for output, want in case["outputs"].items():
                assert abs(got[output] - want[i]) <= case["atol"][output], (key, output, i)


def test_content_hash_recomputed_from_the_page_matches_every_manifest_entry():
    manifest = json.loads((RELEASE / "manifest.json").read_text())
    entries = [e for e in manifest["files"] if "content_sha256" in e]
    assert len(entries) >= 6
    for entry in entries:
        table = pq.read_table(RELEASE / entry["path"])
        h = hashlib.sha256()
        for name, column in zip(table.column_names, table.columns):
            h.update(f"{name}\0{column.type}\0{len(column)}\0".encode())
            for value in column.to_pylist():
                if str(column.type) == "string":
                    h.update(len(value.encode()).to_bytes(8, "little") + value.encode())
                elif str(column.type) == "double":
                    h.update(np.float64(value).astype("<f8").tobytes())
                elif str(column.type) == "int64":
                    h.update(int(value).to_bytes(8, "little", signed=True))
                else:
                    assert str(column.type) == "bool", column.type
                    h.update(bytes([int(value)]))
        assert h.hexdigest() == entry["content_sha256"], entry["path"]
        assert pq.ParquetFile(RELEASE / entry["path"]).metadata.row_group(0).column(0).compression == "ZSTD"


def test_the_writer_puts_one_conformance_file_beside_every_model_and_verify_checks_them(pack_with_vectors):
    pack = load_pack(RELEASE)
    models = {k: (pack.entry(k), pack.document(k)) for k in pack.models}
    files = assemble(pack.meta | {"models": pack.meta["models"]}, models, {}, {})
    assert sorted(n for n in files if n.startswith("conformance/")) == sorted(
        f"conformance/{k.replace('/', '-')}.json" for k in pack.models)
    checked = verify_folder(pack_with_vectors)
    assert "conformance vectors: 192 points of 6 models match the reference reader" in checked
    assert "pack.json, manifest.json and 12 model and conformance documents match their JSON Schemas" in checked


def rewrite(folder: Path, name: str, edit) -> None:
    doc = json.loads((folder / name).read_text())
    edit(doc)
    (folder / name).write_text(json.dumps(doc))
    files = {p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*")
             if p.is_file() and p.name != "manifest.json"}
    (folder / "manifest.json").write_bytes(manifest_for(files))


def test_verify_refuses_a_vector_the_reader_does_not_reproduce(pack_with_vectors, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(pack_with_vectors, bad)
    rewrite(bad, "conformance/hull.json",
            lambda d: d["cases"][0]["outputs"]["resistance_n"].__setitem__(3, d["cases"][0]["outputs"]["resistance_n"][3] * 1.001))
    with pytest.raises(PackError, match=r"conformance vectors: model 'hull' resistance_n resistance_n at point 3"):
        verify_folder(bad)


@pytest.mark.parametrize("name, edit, where", [
    ("models/hull.json", lambda d: d["spline"].pop("knots"), "models/hull.json does not match its schema at spline"),
    ("models/surface-bem-sails.json", lambda d: d["parts"][1].__setitem__("kernel", "cubical"),
     "models/surface-bem-sails.json does not match its schema at parts/1/kernel"),
    ("conformance/foil-rudder.json", lambda d: d["cases"][0].pop("atol"),
     "conformance/foil-rudder.json does not match its schema at cases/0"),
])
def test_verify_checks_every_model_document_against_its_family_schema(pack_with_vectors, tmp_path, name, edit, where):
    bad = tmp_path / "bad"
    shutil.copytree(pack_with_vectors, bad)
    rewrite(bad, name, edit)
    with pytest.raises(PackError, match=where):
        verify_folder(bad)
