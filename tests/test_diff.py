"""``coefpack diff``: a pack against itself is the same; one changed CFD case names the coefficients it moved."""

from __future__ import annotations

import json
import math
from importlib.util import find_spec

import numpy as np
import pytest

from coefpack import load_pack
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.pack.writer import archive_bytes
from coefpack.pipeline.report.diff import diff_packs

from conftest import ROOT, run_cli, tree_digest
from test_report import copy_demo

STAGES = ("aero", "foils", "hull")
CHANGED_CASE = "ru-0057"


def perturb_case(campaign, case_id: str, column: str, factor: float) -> None:
    """Scale one value of one CFD case (the 'one changed CFD case' of the issue)."""
    path = campaign / "cfd" / "rudder.csv"
    lines = path.read_text().splitlines()
    h = next(i for i, ln in enumerate(lines) if ln.startswith("case_id"))
    cols = lines[h].split(",")
    j = cols.index(column)
    for i in range(h + 1, len(lines)):
        f = lines[i].split(",")
        if f[0] == case_id:
            f[j] = repr(float(f[j]) * factor)
            lines[i] = ",".join(f)
            break
    else:
        raise AssertionError(f"no case {case_id}")
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture(scope="session")
def packs(tmp_path_factory):
    """(original, perturbed) builds of the demo's sails, foils and hull."""
    tmp = tmp_path_factory.mktemp("diff")
    a, _ = build_campaign(copy_demo(tmp / "raw-a"), out_dir=tmp / "a", stages=STAGES)
    raw_b = copy_demo(tmp / "raw-b")
    perturb_case(raw_b, CHANGED_CASE, "lift_n", 1.5)
    b, _ = build_campaign(raw_b, out_dir=tmp / "b", stages=STAGES)
    return a, b


def test_a_pack_against_itself_is_same(packs, tmp_path):
    a, _ = packs
    d = diff_packs(load_pack(a), load_pack(a))
    assert d.status == "same" and not d.coefficients and not d.changed
    archive = tmp_path / "a.zip"
    archive.write_bytes(archive_bytes(load_pack(a).files))
    done = run_cli("diff", str(a), str(archive))
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("same:")


def test_one_changed_cfd_case_names_the_coefficients_it_moved(packs):
    a, b = packs
    pa, pb = load_pack(a), load_pack(b)
    d = diff_packs(pa, pb)
    assert d.status == "changed"
    assert d.changed == ["foil/rudder"] and d.unchanged == ["aero/downwind", "aero/upwind", "foil/daggerboard",
                                                              "hull"]
    assert d.raw_files_changed == ["cfd/rudder.csv"]
    doc_a, doc_b = pa.document("foil/rudder")["coefficients"], pb.document("foil/rudder")["coefficients"]
    moved = {c.name.split("/")[-1]: c for c in d.coefficients if c.name.startswith("coefficients/")}
    # only the lift regression (eq. 18) saw the change: exactly its coefficients moved
    assert set(moved) == {n for n in doc_a if doc_a[n]["estimate"] != doc_b[n]["estimate"]}
    assert set(moved) and all(doc_a[n]["quantity"] == "al_m2" for n in moved)
    for n, c in moved.items():
        delta = doc_b[n]["estimate"] - doc_a[n]["estimate"]
        assert c.delta == pytest.approx(delta, rel=1e-12)
        assert c.sigmas == pytest.approx(delta / math.hypot(doc_a[n]["stderr"], doc_b[n]["stderr"]), rel=1e-12)
    surfaces = {s.output: s for s in d.surfaces if s.model == "foil/rudder"}
    assert "ad_m2" not in surfaces and "as_m2" not in surfaces  # unmoved outputs are not listed
    al = surfaces["al_m2"]
    assert al.max_abs_change > 0
    at = [np.array([al.at[k]]) for k in ("u_mps", "leeway_deg", "pitch_deg", "fly_mm")]
    change = abs(pb.foil("rudder").force_areas(*at).al_m2[0] - pa.foil("rudder").force_areas(*at).al_m2[0])
    assert al.max_abs_change == pytest.approx(change, rel=1e-12)
    # the scale is the regression's residual standard deviation, sqrt(SS / (n - p)), p = 5 terms of eq. 18
    cases = pa.qa("foil/rudder")["cases"]
    r = np.asarray(cases["al_m2"]) - np.asarray(cases["al_m2_fit"])
    assert al.scale == pytest.approx(np.sqrt(np.sum(r ** 2) / (r.size - 5)), rel=1e-9)
    assert al.in_scale == pytest.approx(al.max_abs_change / al.scale)


def test_diff_cli_exit_status_json_and_html(packs, tmp_path):
    a, b = packs
    done = run_cli("diff", str(a), str(b), "--json", "--out", str(tmp_path / "d"))
    assert done.returncode == 3, done.stderr
    doc = json.loads(done.stdout)
    assert doc["status"] == "changed" and doc["changed"] == ["foil/rudder"]
    assert json.loads((tmp_path / "d" / "diff.json").read_text()) == doc
    page = (tmp_path / "d" / "diff.html").read_text()
    assert "<img " in page and "foil/rudder" in page
    missing = run_cli("diff", str(a), str(tmp_path / "nowhere"))
    assert missing.returncode == 1 and "no such pack" in missing.stderr and "Traceback" not in missing.stderr
    assert run_cli("diff", str(a)).returncode == 2
    before = tree_digest(a)
    into_pack = run_cli("diff", str(a), str(b), "--out", str(a))
    assert into_pack.returncode == 1 and "holds a pack" in into_pack.stderr and into_pack.stderr.count("\n") == 1
    assert tree_digest(a) == before


def test_diff_with_a_boat_reports_no_vmg_change_for_the_same_pack(packs):
    """``--boat`` hands both packs to ``coefpack.vpp.compare.vmg_change``; identical packs change nothing."""
    assert find_spec("coefpack.vpp.compare") is not None, "coefpack.vpp.compare is not written yet"
    out = packs[0]
    done = run_cli("diff", str(out), str(out), "--json", "--boat", str(ROOT / "vpp" / "boats" / "nacra17.toml"),
                   "--tws-kts", "12")
    assert done.returncode == 0, done.stderr
    vmg = json.loads(done.stdout)["vmg_change"]
    numbers = [v for v in _leaves(vmg) if isinstance(v, (int, float)) and not isinstance(v, bool)]
    changes = [v for k, v in _items(vmg) if any(w in k for w in ("change", "delta", "diff"))]
    assert numbers and changes and all(v == 0 for v in changes)


def _items(doc, key=""):
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _items(v, k)
    elif isinstance(doc, list):
        for v in doc:
            yield from _items(v, key)
    elif isinstance(doc, (int, float)) and not isinstance(doc, bool):
        yield key, doc


def _leaves(doc):
    return [v for _, v in _items(doc)]


def noisy_copy(pack, dst, relative: float = 1e-13) -> str:
    """A copy of ``pack`` with one rudder coefficient moved by ``relative`` (as other BLAS kernels would);
    returns the coefficient's name."""
    from coefpack.pipeline.pack.reader import read_files
    from coefpack.pipeline.pack.writer import manifest_for, write_folder

    files = read_files(pack)
    doc = json.loads(files["models/foil-rudder.json"])
    name = sorted(doc["coefficients"])[0]
    doc["coefficients"][name]["estimate"] *= 1 + relative
    files["models/foil-rudder.json"] = json.dumps(doc, sort_keys=True, indent=1).encode() + b"\n"
    files.pop("manifest.json")
    files["manifest.json"] = manifest_for(files)
    write_folder(files, dst)
    return name


def test_numerical_noise_is_same_and_a_real_change_is_not(packs, tmp_path):
    """A model number moved by 1e-13 relative (other BLAS kernels) is noise under the policy; --rtol 0 sees it."""
    from coefpack.pipeline.reproducibility import RTOL

    a, b = packs
    name = noisy_copy(a, tmp_path / "noisy")
    done = run_cli("diff", str(a), str(tmp_path / "noisy"))
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.startswith("same within numerical noise (largest relative change 1e-13)"), done.stdout
    strict = run_cli("diff", str(a), str(tmp_path / "noisy"), "--rtol", "0", "--atol", "0")
    assert strict.returncode == 3 and f"coefficients/{name}" in strict.stdout
    assert 1e-13 < RTOL
    changed = run_cli("diff", str(a), str(b))  # one raw CFD value changed: beyond any noise
    assert changed.returncode == 3 and changed.stdout.startswith("changed")
    assert run_cli("diff", str(a), str(b), "--rtol", "nan").returncode == 2
