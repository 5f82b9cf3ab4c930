"""``coefpack report``: a self-contained page that renders in a real browser, and numbers that are right."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from coefpack import load_pack
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.pack.format import canonical_json
from coefpack.pipeline.pack.writer import archive_bytes, manifest_for, write_folder
from coefpack.pipeline.report.report import build_report, write_report

from conftest import DEMO, run_cli, with_qa

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def copy_demo(dst: Path) -> Path:
    """A copy of the demo campaign without its ground truth, to build parts of or to change."""
    root = dst / "nacra17-demo"
    shutil.copytree(DEMO, root, ignore=shutil.ignore_patterns("truth"))
    return root


@pytest.fixture(scope="session")
def report_dir(demo_build, tmp_path_factory) -> Path:
    """The report of the demo campaign (conftest's session build: every stage, raw data, empty cache)."""
    return write_report(demo_build, tmp_path_factory.mktemp("rendered") / "report")


def chromium(*args: str, tmp: Path) -> subprocess.CompletedProcess:
    assert CHROMIUM.exists(), ("headless Chromium (/usr/bin/chromium, Debian package 'chromium') is needed to "
                               "check that the report renders; CI installs it")
    profile = tmp / f"profile-{len(list(tmp.glob('profile-*')))}"
    return subprocess.run([str(CHROMIUM), *CHROMIUM_FLAGS, f"--user-data-dir={profile}", *args],
                          capture_output=True, text=True, timeout=120)


def browser_status(page: Path, tmp: Path) -> dict:
    """The verdict the page's own script wrote into <body> after load."""
    dom = chromium("--virtual-time-budget=10000", "--dump-dom", page.resolve().as_uri(), tmp=tmp).stdout
    body = re.search(r"<body([^>]*)>", dom)
    assert body, f"no <body> in the dumped DOM: {dom[:300]!r}"
    return dict(re.findall(r'data-([a-z-]+)="([^"]*)"', body.group(1)))


def test_report_renders_in_chromium(report_dir, tmp_path):
    page = report_dir / "report.html"
    text = page.read_text()
    n_fig = text.count('<svg class="fig"')
    summary = json.loads((report_dir / "qa.json").read_text())
    assert n_fig == summary["images"] >= 21 and "<img " not in text  # every figure inline, vector
    status = browser_status(page, tmp_path)
    assert status == {"report-status": "ok", "images-total": "0", "images-broken": "0", "script-errors": "0",
                      "figures-total": str(n_fig), "labels-clipped": "0", "clipped-labels": ""}
    shot = tmp_path / "report.png"
    chromium("--window-size=1200,3000", f"--screenshot={shot}", page.resolve().as_uri(), tmp=tmp_path)
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 10_000


def test_browser_check_catches_a_broken_image_a_script_error_and_a_clipped_label(report_dir, tmp_path):
    text = (report_dir / "report.html").read_text()
    # one label pushed 5000 units right, far outside its figure's viewBox: the browser clips it
    first = re.search(r'<svg class="fig".*?<text ', text, re.S).end()
    label = re.match(r"[^>]*>([^<]*)<", text[first:]).group(1)
    broken = text[:first] + 'dx="5000" ' + text[first:]
    broken = broken.replace("</body>", '<img alt="broken" src="data:image/png;base64,AAAA">'
                                       "<script>no_such_function();</script></body>")
    page = tmp_path / "broken.html"
    page.write_text(broken)
    status = browser_status(page, tmp_path)
    assert status["report-status"] == "failed"
    assert status["images-broken"] == "1" and status["script-errors"] == "1"
    assert status["labels-clipped"] == "1" and status["clipped-labels"] == label.strip()


def test_report_is_self_contained(report_dir):
    text = (report_dir / "report.html").read_text()
    refs = re.findall(r'(?:src|href)="([^"]*)"', text)
    assert refs and all(r.startswith(("data:image/png;base64,", "#")) for r in refs)
    assert "http://" not in text and "https://" not in text and "<link" not in text


def test_every_family_has_its_figures(report_dir):
    fits = json.loads((report_dir / "qa.json").read_text())["fits"]
    assert {k: v["renderer"] for k, v in fits.items()} == {
        "aero/downwind": "aero", "aero/upwind": "aero", "foil/daggerboard": "foil", "foil/rudder": "foil",
        "hull": "hull", "surface/bem-sails": "surface", "twist/upwind": "twist"}
    titles = {k: " | ".join(v["figures"]) for k, v in fits.items()}
    assert "Fig. 5-6" in titles["aero/upwind"] and "Fig. 7" in titles["aero/upwind"]
    assert "Fig. 10-11" in titles["foil/rudder"] and "Fig. 15" in titles["hull"]
    assert "CV error of every candidate" in titles["surface/bem-sails"]
    assert all(not v["missing"] for v in fits.values())


def test_twist_section_shows_lattice_loading_lines_and_published_rates(demo_build, report_dir):
    pack = load_pack(demo_build)
    page = (report_dir / "report.html").read_text()
    sec = json.loads((report_dir / "qa.json").read_text())["fits"]["twist/upwind"]   # one per sail set
    assert sec["renderer"] == "twist" and not sec["missing"]
    titles = " | ".join(sec["figures"])
    assert "lattice" in titles and "loading" in titles and "cdi and vce" in titles
    qa = pack.qa("twist/upwind")
    t = np.array([p["twist_deg"] for p in qa["points"]])
    vce = np.array([p["vce"] for p in qa["points"]])
    slope, intercept = np.polyfit(t, vce, 1)  # the line, refitted independently
    r = vce - (intercept + slope * t)
    assert sec["metrics"]["vce"]["r2"] == pytest.approx(1 - np.sum(r ** 2) / np.sum((vce - vce.mean()) ** 2),
                                                        rel=1e-6)
    published = qa["published_nacra17"]["dvce_dtwist_per_deg"]
    assert f"{published:.4g}" in page and f"{qa['rates']['dvce_dtwist_per_deg']:.4g}" in page


def test_fit_statistics_match_the_raw_data(demo_build, report_dir):
    """R², RMSE, max error recomputed from the input tables and the pack readers (not the QA documents)."""
    pack = load_pack(demo_build)
    fits = json.loads((report_dir / "qa.json").read_text())["fits"]
    rho = pack.boat["rho_water_kgm3"]
    t = pack.table("foil-rudder").to_pydict()
    u, lw, pt, fly = (np.asarray(t[c], float) for c in ("u_mps", "leeway_deg", "pitch_deg", "fly_mm"))
    measured = np.asarray(t["lift_n"], float) / (0.5 * rho * u ** 2)  # eq. 17
    fitted = pack.foil("rudder").force_areas(u, lw, pt, fly).al_m2
    r = measured - fitted
    m = fits["foil/rudder"]["metrics"]["al_m2"]
    assert m["n"] == len(u)
    assert m["r2"] == pytest.approx(1 - np.sum(r ** 2) / np.sum((measured - measured.mean()) ** 2), rel=1e-9)
    assert m["rmse"] == pytest.approx(np.sqrt(np.mean(r ** 2)), rel=1e-9)
    assert m["max_abs_error"] == pytest.approx(np.max(np.abs(r)), rel=1e-9)
    assert m["cv_rmse"] > m["rmse"]  # held-out error of a least-squares fit exceeds its in-sample error

    h = pack.table("hull").to_pydict()
    res = np.asarray(h["resistance_n"], float)
    fit_h = pack.hull().resistance_n(np.asarray(h["u_mps"], float), np.asarray(h["buoyancy_m3"], float))
    mh = fits["hull"]["metrics"]["resistance_n"]
    assert mh["max_abs_error"] == pytest.approx(np.max(np.abs(res - fit_h)), abs=1e-9)
    # The hull's CV figure is its own leave-one-speed-out error, larger than the in-sample one.
    assert mh["cv_method"] == "leave-one-speed-out"
    assert mh["cv_rmse"] == pytest.approx(pack.qa("hull")["cross_validation"]["leave_one_speed_out"]["rmse_n"])
    assert mh["cv_rmse"] > mh["rmse"]

    outliers = {(o["case_id"], o["quantity"]) for o in fits["foil/daggerboard"]["outliers"]}
    assert outliers == {(o["case_id"], o["quantity"]) for o in pack.qa("foil/daggerboard")["outliers"]}
    excluded = {e["case_id"] for e in fits["foil/rudder"]["exclusions"]}
    assert excluded == {e["case_id"] for e in pack.meta["exclusions"] if e["path"] == "cfd/rudder.csv"}


def test_summary_shows_missing_stages_gates_and_synthetic(tmp_path):
    root = copy_demo(tmp_path / "raw")
    toml = root / "campaign.toml"
    toml.write_text(with_qa(toml.read_text(), '[qa]\nmin_r2 = 0.9985\non_fail = "warn"\n'))
    out, result = build_campaign(root, out_dir=tmp_path / "pack", stages=("foils",))
    page, summary = build_report(load_pack(out))
    assert summary["synthetic"] is True and "SYNTHETIC DATA" in page
    assert summary["missing"]["hull"] == "not selected for this build"
    assert "not selected for this build" in page
    warned = {(g["model"], g["figure"]) for g in summary["gates"]["warned"]}
    expected = {(g["model"], g["figure"]) for g in result.gates if g["status"] == "failed"}
    assert warned == expected != set()
    for g in summary["gates"]["warned"]:
        assert g["value"] < 0.9985 and g["gate"] == "min_r2"
    for model, figure in warned:
        assert f"{model}: {figure} = " in page  # the message names the fit and the figure
    assert summary["gates"]["failed"] == [] and summary["gates"]["passed"] > 0


def test_unknown_and_incomplete_qa_documents_degrade(demo_build, tmp_path):
    pack = load_pack(demo_build)
    files = {k: v for k, v in pack.files.items() if k != "manifest.json"}
    meta = json.loads(files["pack.json"])
    aero = json.loads(files["qa/aero-upwind.json"])
    del aero["drag_polar"]
    files["qa/aero-upwind.json"] = canonical_json(aero)
    foil = json.loads(files["qa/foil-rudder.json"])
    del foil["cases"]
    files["qa/foil-rudder.json"] = canonical_json(foil)
    files["qa/mystery.json"] = canonical_json({"sweep": {"x": [0.0, 1.0, 2.0, 3.0], "y": [0.0, 1.0, 4.0, 9.0]},
                                               "fit": {"r2": 0.5}})
    meta["qa"].append({"key": "mystery", "file": "qa/mystery.json"})
    # only three QA documents kept (the others' models stay): faster, and models without QA get listed
    dropped = [q for q in meta["qa"] if q["key"] not in ("aero/upwind", "foil/rudder", "mystery")]
    meta["qa"] = [q for q in meta["qa"] if q not in dropped]
    for q in dropped:
        del files[q["file"]]
    files["pack.json"] = canonical_json(meta)
    files["manifest.json"] = manifest_for(files)
    write_folder(files, tmp_path / "odd")
    page, summary = build_report(load_pack(tmp_path / "odd"))
    fits = summary["fits"]
    assert sorted(fits) == ["aero/upwind", "foil/rudder", "mystery"]
    assert "models without a QA document: aero/downwind, foil/daggerboard, hull, surface/bem-sails" in page
    assert "drag_polar (Fig. 7)" in fits["aero/upwind"]["missing"]
    assert any("Fig. 5-6" in t for t in fits["aero/upwind"]["figures"])  # the rest is still drawn
    assert fits["foil/rudder"]["renderer"] == "generic" and "'cases'" in fits["foil/rudder"]["missing"][0]
    assert fits["mystery"]["renderer"] == "generic" and fits["mystery"]["figures"]
    assert fits["mystery"]["metrics"]["fit/r2"]["r2"] == 0.5
    assert "not in this QA document: drag_polar" in page


def test_report_cli_reads_an_archive_and_never_writes_into_the_pack(tmp_path):
    out, result = build_campaign(copy_demo(tmp_path / "raw"), out_dir=tmp_path / "pack", stages=("hull",))
    archive = tmp_path / "pack.zip"
    archive.write_bytes(archive_bytes(result.files))
    done = run_cli("report", str(archive), "--out", str(tmp_path / "rep"))
    assert done.returncode == 0, done.stderr
    page, summary = build_report(load_pack(out))  # the folder, in this process: the same bytes
    assert (tmp_path / "rep" / "report.html").read_text() == page
    assert (tmp_path / "rep" / "qa.json").read_bytes() == canonical_json(summary)
    refused = run_cli("report", str(out), "--out", str(out))
    assert refused.returncode == 1 and "a report cannot go into (or replace) a pack folder" in refused.stderr
    assert "Traceback" not in refused.stderr
    load_pack(out)  # still intact


def _section_html(page: str, key: str) -> str:
    """The HTML of one section of the page, from its heading to the next one."""
    start = page.index(f'<h2 id="fit-{key.replace("/", "-")}">')
    end = page.find("<h2 ", start + 1)
    return page[start:end if end > 0 else len(page)]


def test_summary_names_every_model_its_worst_gate_and_its_cross_validated_error(demo_build, report_dir):
    pack = load_pack(demo_build)
    page = (report_dir / "report.html").read_text()
    fits = json.loads((report_dir / "qa.json").read_text())["fits"]
    summary = page[:page.index('<h2 id="fit-')]
    gates = pack.meta["gates"]
    assert f"gates passed: 0 failed, 0 warned, {len(gates)} passed of {len(gates)}" in summary
    for m in pack.meta["models"]:
        key = m["key"]
        assert f'<a href="#fit-{key.replace("/", "-")}">{key}</a>' in summary
        mine = [g for g in gates if g["model"] == key]
        if mine:  # the worst gated figure: least margin above its limit, recomputed here
            worst = min(mine, key=lambda g: g["value"] - g["limit"] if g["gate"] == "min_r2"
                        else g["limit"] - g["value"])
            assert f"{worst['figure']} = {worst['value']:.4g} (limit {worst['limit']:.4g})" in summary
        # the least predictable quantity by Q² = 1 - CV MSE / variance, recomputed from the metrics
        q2 = {q: 1 - v["cv_rmse"] ** 2 / v["variance"] for q, v in fits[key]["metrics"].items()
              if v.get("cv_rmse") is not None and v.get("variance")}
        assert q2, f"{key} has no cross-validated figure"
        q = min(q2, key=lambda k: (q2[k], k))
        assert f"{q}: Q² {q2[q]:.6g}, CV RMSE {fits[key]['metrics'][q]['cv_rmse']:.4g}" in summary
    # the variance is the data's: the hull's measured resistance, from the input table
    res = np.asarray(pack.table("hull").to_pydict()["resistance_n"], float)
    assert fits["hull"]["metrics"]["resistance_n"]["variance"] == pytest.approx(np.var(res), rel=1e-12)
    gate_table = summary[summary.index("QA gates"):]
    assert "<details>" not in gate_table[:gate_table.index("</table>")]  # every gate in view


def test_tables_hold_values_not_python_lists_and_long_ones_fold(demo_build, report_dir):
    page = (report_dir / "report.html").read_text()
    cells = re.findall(r"<td[^>]*>([^<]*)</td>", page)
    assert cells and not [c for c in cells if c.startswith(("[", "{"))]
    twist = _section_html(page, "twist/upwind")
    sens = twist[twist.index("Sensitivity of the rates to cl_ref"):]
    qa = load_pack(demo_build).qa("twist/upwind")["cl_sensitivity"]
    first_row = sens[sens.index("<tr>", sens.index("<tr>") + 1):sens.index("</tr>", sens.index("</tr>") + 1)]
    numbers = [x for v in qa[0].values() for x in (v if isinstance(v, list) else [v])]
    assert len(numbers) == first_row.count("<td") == 9
    for value in numbers:
        assert f">{value:.4g}<" in first_row  # each number in its own cell, lists spread over columns
    for table in re.findall(r"(<details>)?<summary>(\d+) rows", page):
        assert int(table[1]) > 12
    foil = _section_html(page, "foil/rudder")
    assert "<details><summary>" in foil  # the mean residual at every level is long: folded


def test_borrowed_span_is_said_where_the_line_is_drawn(demo_build, report_dir):
    pack = load_pack(demo_build)
    page = (report_dir / "report.html").read_text()
    for key in ("aero/downwind", "aero/upwind"):
        src = pack.qa(key)["drag_polar"].get("source_sail_set")
        fig7 = re.search(r"<figcaption>([^<]*Fig\. 7[^<]*)</figcaption>(<svg.*?</svg>)", _section_html(page, key),
                         re.S)
        borrowed = src not in (None, key.split("/")[1])
        assert (f"borrowed from sail set &#39;{src}&#39;" in fig7.group(1)) is borrowed
        assert ("span borrowed" in fig7.group(2)) is borrowed  # in the legend, inside the figure
    assert pack.qa("aero/downwind")["drag_polar"]["source_sail_set"] == "upwind"  # the demo borrows


def test_an_interpolant_reports_no_r2_but_its_cross_validated_error(demo_build, report_dir):
    pack = load_pack(demo_build)
    fits = json.loads((report_dir / "qa.json").read_text())["fits"]
    surf = pack.surface("bem-sails")
    tab = pack.table("sweep-bem-sails").to_pydict()
    pred = surf.predict(**{i: np.asarray(tab[i], float) for i in surf.inputs})
    forces = [o for o in fits["surface/bem-sails"]["metrics"] if o.startswith("cf")]
    assert len(forces) == 3
    for o in forces:  # forces need no moment transfer: the reader reproduces the table's rows to rounding
        data = np.asarray(tab[o], float)
        assert np.sqrt(np.mean((np.asarray(pred[o], float) - data) ** 2)) < 1e-9 * np.std(data)
    for o, m in fits["surface/bem-sails"]["metrics"].items():
        assert m["interpolates"] is True and m["r2"] is None
        assert m["cv_rmse"] is not None and m["cv_method"].startswith("5-fold CV")  # the figure to judge it by
    page = _section_html((report_dir / "report.html").read_text(), "surface/bem-sails")
    assert page.count("— (interpolant)") == len(fits["surface/bem-sails"]["metrics"])
    rudder = fits["foil/rudder"]["metrics"]["al_m2"]
    assert rudder["interpolates"] is False and 0.9 < rudder["r2"] < 1  # a regression keeps its R²
