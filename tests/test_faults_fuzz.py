"""Property-based fuzzing of the ingest (issue 16), with hypothesis.

Each example mutates one cell, header, encoding, row or ``campaign.toml``
value of a one-stage copy of the demo campaign and builds it through the CLI
(in-process, as ``coefpack -q build``). The property, for every input:

* exit 0 and a pack that verifies, or exit 1 with exactly one line
  ``error: ...`` naming the mutated file (or the model its fit feeds), with
  line and column where the error has them;
* never a traceback (any other exception escapes and fails the example);
* on failure the previous build is byte for byte unchanged and nothing is
  left beside it.

``make test`` runs a few derandomized examples per file (reproducible);
``make fuzz`` sets ``COEFPACK_FUZZ_EXAMPLES`` for a long random run. Inputs
that once failed are kept in ``REGRESSIONS`` below.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shutil
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from coefpack.pipeline.cli import main
from coefpack.pipeline.pack.verify import verify_folder

from conftest import run_cli, tree_digest
from faultkit import ONE_FILE, one_file_campaign

LONG = "COEFPACK_FUZZ_EXAMPLES" in os.environ
FUZZ = settings(max_examples=int(os.environ.get("COEFPACK_FUZZ_EXAMPLES", "8")), derandomize=not LONG,
                deadline=None, database=None, print_blob=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
# The model each file feeds: a FitError names it instead of the file.
MODEL = {"cfd/hull.csv": "hull", "cfd/daggerboard.csv": "foil/daggerboard", "windtunnel/upwind.csv": "aero"}


@pytest.fixture(scope="module")
def baselines(tmp_path_factory):
    """Per fuzzed file: the clean campaign, its good build and a shared stage cache."""
    root = tmp_path_factory.mktemp("fuzz")
    out = {}
    for i, rel in enumerate(sorted(ONE_FILE)):
        campaign = one_file_campaign(root / f"c{i}", rel)
        pack, cache = root / f"pack{i}", root / f"cache{i}"
        code, err = run_build(campaign, pack, cache)
        assert code == 0, err
        out[rel] = (campaign, pack, cache)
    return out


def run_build(campaign: Path, out: Path, cache: Path, fresh: bool = False) -> tuple[int, str]:
    """``coefpack -q build`` in this interpreter, or with ``fresh`` in a new one (as a user runs it)."""
    if fresh:
        result = run_cli("-q", "build", str(campaign), "--out", str(out), "--cache", str(cache))
        return result.returncode, result.stderr
    stderr, stdout = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(stdout):
        code = main(["-q", "build", str(campaign), "--out", str(out), "--cache", str(cache)])
    return code, stderr.getvalue()


def check_build(baseline, rel: str, files: dict[str, bytes], fresh: bool = False) -> None:
    """Build the campaign with ``files`` replaced and assert the property of the module docstring."""
    campaign, good, cache = baseline
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        shutil.copytree(campaign, root / "c")
        for name, data in files.items():
            (root / "c" / name).write_bytes(data)
        out = root / "fits" / "pack"
        shutil.copytree(good, out)
        before, around = tree_digest(out), sorted(os.listdir(out.parent))
        code, err = run_build(root / "c", out, cache, fresh)
        if code == 0:
            verify_folder(out)
            return
        lines = err.strip().splitlines()
        assert code == 1 and len(lines) == 1 and lines[0].startswith("error: "), (code, err)
        assert "Traceback" not in err
        named = [Path(n).name for n in files] + [f"error: {MODEL[rel]}", "QA gate failed"]
        assert any(n in lines[0] for n in named), lines[0]
        assert tree_digest(out) == before and sorted(os.listdir(out.parent)) == around


# -- strategies ---------------------------------------------------------------------------------
SPECIAL_CELLS = ["", " ", "nan", "NaN", "-nan", "inf", "-inf", "Infinity", "1e308", "-1e308", "1e309", "4e-324",
                 "-0", "0", "0x10", "1_000", "1,5", "1.5.2", "true", "NA", "None", '"', '""', "'", "\\", "\x00",
                 "\ufeff1", "١٢", "1e", "e5", "--1", "+1", "9" * 400, "1" * 30]
CELL = st.one_of(st.sampled_from(SPECIAL_CELLS), st.floats().map(repr),
                 st.integers(-10**30, 10**30).map(str), st.text(max_size=8))
HEADER = st.one_of(st.sampled_from(["", "u", "u_kts", "u_xyz", "U_MPS", "case_id", "resistance_n", "awa_rad",
                                    "fly_m", "converged", "sail_set", "point_id", "a,b", "\ufeffu_mps"]),
                   st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=12))
TOML_VALUE = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "+nan", "1e308", "-1e308", "1e400", "0", "-0.0", "1e-320", "0.0",
                     '"\\u0000"', '"cfd/hull.csv\\u0000"', '"../x"', '"/etc/passwd"', '""', "[]", "[nan, 1.0]",
                     "[1.0]", "[2.0, 1.0]", "{}", "true", "1979-05-27T07:32:00Z", "07:32:00", '"' + "a" * 300 + '"',
                     "9223372036854775807", "-9223372036854775808", "0x7fffffff", "1_000", '"CON"', "'x'"]),
    st.floats().map(lambda v: repr(v).replace("inf", "inf").replace("nan", "nan")),
    st.integers(-10**20, 10**20).map(str),
    st.text(max_size=12).map(lambda s: '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'))


def _split(text: str) -> tuple[list[str], int]:
    lines = text.split("\n")
    header = next(i for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("#"))
    return lines, header


@st.composite
def csv_mutation(draw, text: str) -> bytes:
    lines, header = _split(text)
    rows = [i for i in range(header + 1, len(lines)) if lines[i].strip()]
    kind = draw(st.sampled_from(["cell", "cell", "header", "encoding", "rows"]))
    if kind in ("cell", "header"):
        at = header if kind == "header" else draw(st.sampled_from(rows))
        cells = lines[at].split(",")
        j = draw(st.integers(0, len(cells) - 1))
        cells[j] = draw(HEADER if kind == "header" else CELL)
        lines[at] = ",".join(cells)
        return "\n".join(lines).encode("utf-8", "surrogatepass")
    if kind == "rows":
        how = draw(st.sampled_from(["drop", "duplicate", "extra cell", "all but one", "none", "comment"]))
        at = draw(st.sampled_from(rows))
        if how == "drop":
            del lines[at]
        elif how == "duplicate":
            lines.insert(at, lines[at])
        elif how == "extra cell":
            lines[at] += ",1"
        elif how == "all but one":
            lines = lines[:header + 1] + [lines[at]]
        elif how == "none":
            lines = lines[:header + 1]
        else:
            lines.insert(at, "# a comment between rows, ° and é")
        return "\n".join(lines).encode("utf-8")
    return draw(encoding_mutation(text))


@st.composite
def encoding_mutation(draw, text: str) -> bytes:
    data = text.encode("utf-8")
    how = draw(st.sampled_from(["utf-16", "latin-1", "bom", "crlf", "cr", "byte", "truncate", "nul"]))
    at = draw(st.integers(0, len(data)))
    if how == "utf-16":
        return text.encode("utf-16")
    if how == "latin-1":
        return (text[:at] + "é°" + text[at:]).encode("latin-1", "replace")
    if how == "bom":
        return b"\xef\xbb\xbf" + data
    if how == "crlf":
        return data.replace(b"\n", b"\r\n")
    if how == "cr":
        return data.replace(b"\n", b"\r")
    if how == "byte":
        return data[:at] + bytes([draw(st.integers(0, 255))]) + data[at + 1:]
    if how == "truncate":
        return data[:at]
    return data[:at] + b"\x00" + data[at:]


ASSIGNMENT = re.compile(r"^(\s*[A-Za-z_][A-Za-z0-9_]*\s*=\s*)(.*?)(\s+#.*)?$")


@st.composite
def toml_mutation(draw, text: str) -> bytes:
    lines = text.split("\n")
    kind = draw(st.sampled_from(["value", "value", "value", "line", "encoding"]))
    if kind == "encoding":
        return draw(encoding_mutation(text))
    at = draw(st.sampled_from([i for i, ln in enumerate(lines) if ASSIGNMENT.match(ln)]))
    if kind == "line":
        how = draw(st.sampled_from(["drop", "duplicate", "section"]))
        if how == "drop":
            del lines[at]
        elif how == "duplicate":
            lines.insert(at, lines[at])
        else:
            lines.insert(at, draw(st.sampled_from(["[boat]", "[[foil]]", "[hull]", "[qa]", "[x]", "[[qa.gate]]"])))
        return "\n".join(lines).encode("utf-8")
    m = ASSIGNMENT.match(lines[at])
    lines[at] = m.group(1) + draw(TOML_VALUE) + (m.group(3) or "")
    return "\n".join(lines).encode("utf-8", "surrogatepass")


# -- the properties -------------------------------------------------------------------------------
@pytest.mark.parametrize("rel", sorted(ONE_FILE))
@FUZZ
@given(data=st.data())
def test_fuzzed_csv_builds_or_fails_in_one_line(baselines, rel, data):
    text = (baselines[rel][0] / rel).read_text(encoding="utf-8")
    check_build(baselines[rel], rel, {rel: data.draw(csv_mutation(text), label=rel)})


@FUZZ
@given(data=st.data())
def test_fuzzed_campaign_toml_builds_or_fails_in_one_line(baselines, data):
    rel = data.draw(st.sampled_from(sorted(ONE_FILE)), label="campaign")
    text = (baselines[rel][0] / "campaign.toml").read_text(encoding="utf-8")
    check_build(baselines[rel], rel, {"campaign.toml": data.draw(toml_mutation(text), label="campaign.toml")})


def _demo_with(rel: str, old: str, new: str, name: str | None = None) -> tuple[str, str, bytes]:
    """``(file fed, file changed, bytes)``: the one-stage campaign of ``rel`` with one edit."""
    from conftest import DEMO

    name = name or rel
    if name == "campaign.toml":
        text = (DEMO / "campaign.toml").read_text(encoding="utf-8").split("\n[windtunnel]")[0] + "\n" + ONE_FILE[rel]
    else:
        text = (DEMO / name).read_text(encoding="utf-8")
    assert old in text
    return rel, name, text.replace(old, new, 1).encode("utf-8")


# Inputs that once gave a traceback (the fault-injection run of issue 16) or that the fuzzer
# found, as (file fed, file changed, bytes): they must keep holding the property.
REGRESSIONS: list[tuple[str, str, bytes]] = [
    _demo_with("cfd/hull.csv", ",0.05,", ",1e308,"),                          # 1e308 in a cell
    _demo_with("cfd/daggerboard.csv", ",-300,", ",1e308,"),                    # ... as a ride height in mm
    _demo_with("windtunnel/upwind.csv", ",6.95287,", ",1e308,"),              # ... as a tunnel speed
    _demo_with("windtunnel/upwind.csv", ",6.95287,", ",4e-324,"),             # a positive speed whose q is 0
    _demo_with("cfd/hull.csv", "E_m = 2.5", "E_m = nan", "campaign.toml"),     # nan in campaign.toml
    _demo_with("cfd/hull.csv", "E_m = 2.5", "E_m = inf", "campaign.toml"),
    _demo_with("cfd/hull.csv", '"cfd/hull.csv"', '"cfd/hu\\u0000ll.csv"', "campaign.toml"),  # NUL in a path
    _demo_with("windtunnel/upwind.csv", "[10.0, 25.0]", "[10.0, nan]", "campaign.toml"),
    # Found by make fuzz: coefficients of ~1e7 made the span fit's variance negative (math domain error).
    _demo_with("windtunnel/upwind.csv", "model_scale = 5.6", "model_scale = 32809", "campaign.toml"),
]


@pytest.mark.parametrize("rel,name,data", REGRESSIONS, ids=[f"{r[1]}-{i}" for i, r in enumerate(REGRESSIONS)])
def test_fuzz_regressions(baselines, rel, name, data):
    check_build(baselines[rel], rel, {name: data}, fresh=True)
