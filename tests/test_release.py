"""``coefpack release``: immutable, verified, changelogged, reproducible byte for byte."""

from __future__ import annotations

import json
from pathlib import Path
import shutil

import pytest

from coefpack import load_pack
from coefpack.pipeline.build import Build, build_campaign
from coefpack.pipeline.errors import CoefpackError, PackError
from coefpack.pipeline.pack.verify import verify_folder
from coefpack.pipeline.pack.writer import write_folder
from coefpack.pipeline.report.html import esc
from coefpack.pipeline.report.release import CHANGELOG, release
from coefpack.pipeline.report.report import build_report

from conftest import ROOT, run_cli, tree_digest, with_qa
from test_diff import CHANGED_CASE, STAGES, noisy_copy, perturb_case
from test_report import copy_demo


@pytest.fixture(scope="session")
def builds(tmp_path_factory):
    """Builds of the demo's foils and hull: original, and with one CFD case changed; and their campaigns."""
    tmp = tmp_path_factory.mktemp("release")
    raw_a = copy_demo(tmp / "raw-a")
    raw_b = copy_demo(tmp / "raw-b")
    perturb_case(raw_b, CHANGED_CASE, "lift_n", 1.5)
    a, _ = build_campaign(raw_a, out_dir=tmp / "a", stages=STAGES)
    b, _ = build_campaign(raw_b, out_dir=tmp / "b", stages=STAGES)
    return {"a": a, "b": b, "raw_a": raw_a, "raw_b": raw_b}


def test_release_content_and_changelog(builds, tmp_path):
    releases = tmp_path / "releases"
    first = release(builds["a"], "1.0.0", releases, campaign_dir=builds["raw_a"])
    before = tree_digest(first)
    second = release(builds["b"], "1.1.0", releases, campaign_dir=builds["raw_b"])
    assert tree_digest(first) == before  # releasing again touches nothing already released
    for folder, version in ((first, "1.0.0"), (second, "1.1.0")):
        verify_folder(folder)
        pack = load_pack(folder)
        assert pack.version == version
        assert CHANGELOG in {e["path"] for e in json.loads((folder / "manifest.json").read_text())["files"]}
    # every fitted file is the build's, byte for byte; only pack.json (version) and the manifest differ
    build_files, release_files = tree_digest(builds["b"]), tree_digest(second)
    assert set(release_files) - set(build_files) == {CHANGELOG}
    assert {k for k in build_files if build_files[k] != release_files[k]} == {"pack.json", "manifest.json"}
    meta_build = json.loads((builds["b"] / "pack.json").read_text())
    meta_release = json.loads((second / "pack.json").read_text())
    assert {k for k in meta_build if meta_build[k] != meta_release[k]} == {"pack_version"}

    assert "First release of this campaign." in (first / CHANGELOG).read_text()
    log = (second / CHANGELOG).read_text()
    assert log.startswith("# nacra17-demo 1.1.0\n")
    assert f"Changes since 1.0.0 (manifest sha256 {load_pack(first).sha256})" in log
    assert "- foil/rudder" in log and "foil/daggerboard" not in log and "- cfd/rudder.csv" in log
    doc_a = load_pack(first).document("foil/rudder")["coefficients"]
    doc_b = load_pack(second).document("foil/rudder")["coefficients"]
    moved = [n for n in sorted(doc_a) if doc_a[n]["estimate"] != doc_b[n]["estimate"]]
    assert moved
    for n in moved:
        row = f"| foil/rudder | coefficients/{n} | {doc_a[n]['estimate']:.6g} | {doc_b[n]['estimate']:.6g} |"
        assert row in log
    for n in set(doc_a) - set(moved):
        assert f"coefficients/{n} |" not in log
    page, summary = build_report(load_pack(second))  # the report of a release shows its changelog
    assert summary["pack_version"] == "1.1.0" and esc(log) in page


def test_release_refusals_modify_nothing(builds, tmp_path):
    releases = tmp_path / "releases"
    release(builds["a"], "1.2.0", releases, campaign_dir=builds["raw_a"])
    digest = tree_digest(releases)

    def refused(build, version, match, error=CoefpackError):
        with pytest.raises(error, match=match):
            release(build, version, releases, campaign_dir=builds["raw_b"])
        assert tree_digest(releases) == digest
        assert sorted(p.name for p in (releases / "nacra17-demo").iterdir()) == ["1.2.0"]  # no staging left

    refused(builds["b"], "1.2.0", "already released")
    refused(builds["b"], "1.1.9", "not above the last release 1.2.0")
    refused(builds["b"], "0.9.0", "not above the last release 1.2.0")
    refused(builds["b"], "1.3.0-rc1", "not X.Y.Z")
    refused(builds["b"], "1.3", "not X.Y.Z")
    refused(releases / "nacra17-demo" / "1.2.0", "1.3.0", "release a build, not a release")

    tampered = tmp_path / "tampered"
    shutil.copytree(builds["b"], tampered)
    path = tampered / "models" / "foil-rudder.json"
    path.write_bytes(path.read_bytes() + b" ")  # one byte more: the manifest no longer matches
    refused(tampered, "1.3.0", "does not match its SHA-256", PackError)

    # a build whose QA gate failed with on_fail = "error" (build_campaign would not have written it)
    raw = copy_demo(tmp_path / "raw")
    toml = raw / "campaign.toml"
    toml.write_text(with_qa(toml.read_text(), "[qa]\nmin_r2 = 0.99999\n"))
    result = Build(raw, stages=("foils",)).run()
    assert any(g["status"] == "failed" for g in result.gates)
    write_folder(result.files, tmp_path / "gated")
    verify_folder(tmp_path / "gated")  # a sound pack: only its gate refuses it
    refused(tmp_path / "gated", "1.3.0", "QA gate")

    done = run_cli("release", str(builds["b"]), "--version", "1.0.0", "--releases", str(releases))
    assert done.returncode == 1 and "not above" in done.stderr and "Traceback" not in done.stderr
    assert tree_digest(releases) == digest


def test_release_is_reproducible_byte_for_byte(builds, tmp_path):
    """Rebuild from raw data, release into a fresh folder holding the same previous release: same bytes."""
    one, two = tmp_path / "one", tmp_path / "two"
    first = release(builds["a"], "1.0.0", one, campaign_dir=builds["raw_a"])
    shutil.copytree(first, two / "nacra17-demo" / "1.0.0")
    rebuilt, _ = build_campaign(builds["raw_b"], out_dir=tmp_path / "rebuilt", stages=STAGES)
    a = release(builds["b"], "2.0.0", one, campaign_dir=builds["raw_b"])
    b = release(rebuilt, "2.0.0", two, campaign_dir=builds["raw_b"])
    assert tree_digest(a) == tree_digest(b)
    assert tree_digest(one) == tree_digest(two)


def newest_releases() -> list[tuple[str, str, list[str]]]:
    """``(campaign, newest version, older versions)`` of every campaign under fits/releases/."""
    from coefpack.pipeline.report.release import releases_of

    root = ROOT / "fits" / "releases"
    out = []
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        versions = releases_of(root, folder.name)
        if versions:
            out.append((folder.name, versions[-1], versions[:-1]))
    return out


def test_demo_release_reproduces(demo_build, tmp_path):
    """The newest release of every campaign is what the code makes of raw_data/ today.

    Values within the reproducibility tolerance everywhere (docs/reproducibility.md; provenance's code
    hash and platform excluded), and byte for byte where the release was made on this platform.
    ``demo_build`` (conftest) rebuilds raw_data/nacra17-demo with an empty stage cache.
    """
    from coefpack.pipeline.pack.reader import read_files
    from coefpack.pipeline.reproducibility import compare_packs, platform_id

    releases = newest_releases()
    assert releases, "no release under fits/releases/: run `make release CAMPAIGN=nacra17-demo VERSION=1.0.0`"
    for campaign, version, older in releases:
        committed = ROOT / "fits" / "releases" / campaign / version
        raw = ROOT / "raw_data" / campaign
        assert (raw / "campaign.toml").is_file(), f"{committed} has no campaign {raw} to rebuild it from"
        build = demo_build if campaign == "nacra17-demo" else build_campaign(
            raw, out_dir=tmp_path / campaign, cache_dir=tmp_path / "cache")[0]
        comparison = compare_packs(read_files(build), read_files(committed))
        assert comparison.same, f"{campaign} {version}: {comparison.differences[:5]}"
        if load_pack(committed).provenance.get("platform") != platform_id():
            continue  # another machine made these bytes (or did not say which): values are the contract
        releases_dir = tmp_path / "releases" / campaign
        for v in older:
            shutil.copytree(committed.parent / v, releases_dir / campaign / v)
        ours = release(build, version, releases_dir, campaign_dir=raw, cache_dir=build.parent / "cache")
        assert tree_digest(ours) == tree_digest(committed)


def test_rebuild_on_other_blas_kernels_is_numerically_equivalent(builds, tmp_path):
    """The foils and hull rebuilt with OpenBLAS forced to other kernels: same within the policy's tolerance.

    This machine's kernels are those the committed release was made with; other CPU families are
    emulated with OPENBLAS_CORETYPE (the kernels OpenBLAS would pick there).
    """
    import os
    import subprocess
    import sys

    from coefpack.pipeline.pack.reader import read_files
    from coefpack.pipeline.reproducibility import compare_packs

    raw = copy_demo(tmp_path / "raw")
    code = ("import sys; from coefpack.pipeline.build import build_campaign; "
            f"build_campaign(sys.argv[1], out_dir=sys.argv[2], stages={STAGES!r})")
    for core in ("Haswell", "Sandybridge"):
        env = {**os.environ, "OPENBLAS_CORETYPE": core}
        done = subprocess.run([sys.executable, "-c", code, str(raw), str(tmp_path / core)], env=env,
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        comparison = compare_packs(read_files(builds["a"]), read_files(tmp_path / core))
        assert comparison.same, (core, comparison.differences[:5])


def test_changelog_of_a_rebuild_within_numerical_noise(builds, tmp_path):
    """A release whose models moved by 1e-13 relative only (other kernels) says so and lists no change."""
    releases = tmp_path / "releases"
    release(builds["a"], "1.0.0", releases, campaign_dir=builds["raw_a"])
    name = noisy_copy(builds["a"], tmp_path / "noisy")
    log = (release(tmp_path / "noisy", "1.0.1", releases, campaign_dir=builds["raw_a"]) / CHANGELOG).read_text()
    assert "**same within numerical noise (largest relative change 1e-13)**" in log
    assert "## Changed models" not in log and "## Coefficients" not in log
    strict_releases = tmp_path / "strict"  # holding only 1.0.0: with no tolerance, the noise is a change
    shutil.copytree(releases / "nacra17-demo" / "1.0.0", strict_releases / "nacra17-demo" / "1.0.0")
    done = run_cli("release", str(tmp_path / "noisy"), "--version", "1.0.1", "--releases", str(strict_releases),
                   "--rtol", "0", "--atol", "0", "--campaign-dir", str(builds["raw_a"]))
    assert done.returncode == 0, done.stderr
    strict = (strict_releases / "nacra17-demo" / "1.0.1" / CHANGELOG).read_text()
    assert "**changed**" in strict and "- foil/rudder" in strict and f"coefficients/{name}" in strict


def test_release_refuses_a_build_the_repository_does_not_rebuild(builds, tmp_path):
    """Issue 16: a model edited by hand with its manifest recomputed verifies, but is never released;
    nor is a build whose raw files or code changed since it was made."""
    from coefpack.pipeline.pack.writer import manifest_for

    def edited(name: str, change) -> Path:
        folder = tmp_path / name
        shutil.copytree(builds["a"], folder)
        files = {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}
        change(files)
        files["manifest.json"] = manifest_for({k: v for k, v in files.items() if k != "manifest.json"})
        write_folder(files, folder)
        verify_folder(folder)  # a sound pack by its own hashes
        return folder

    def bump_coefficient(files):
        # a standard error: verify's conformance vectors re-evaluate the model, not its uncertainty
        doc = json.loads(files["models/foil-rudder.json"])
        doc["coefficients"]["AL0"]["stderr"] *= 0.5
        files["models/foil-rudder.json"] = json.dumps(doc, sort_keys=True).encode()

    def other_code(files):
        meta = json.loads(files["pack.json"])
        meta["provenance"]["code_sha256"] = "0" * 64
        files["pack.json"] = json.dumps(meta, sort_keys=True).encode()

    releases = tmp_path / "releases"
    cases = [(edited("hand-edited", bump_coefficient), builds["raw_a"], "models/foil-rudder.json/coefficients/AL0/stderr is not what"),
             (edited("other-code", other_code), builds["raw_a"], "made by other code"),
             (builds["a"], builds["raw_b"], r"raw file \S*/cfd/rudder.csv has changed since the build")]
    for build, raw, words in cases:
        with pytest.raises(CoefpackError, match=words):
            release(build, "1.0.0", releases, campaign_dir=raw)
        assert not releases.exists() or not any(releases.rglob("pack.json"))
    done = run_cli("release", str(cases[0][0]), "--version", "1.0.0", "--releases", str(releases),
                   "--campaign-dir", str(builds["raw_a"]))
    assert done.returncode == 1 and done.stderr.count("\n") == 1 and "not what the raw data" in done.stderr
