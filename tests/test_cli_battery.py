"""Every subcommand against missing, wrong-kind, unreadable and read-only targets: exit 1, one line.

Also: a build whose QA gate fails exits 1 twenty times out of twenty (it used to abort with 134 at
interpreter exit, pyarrow's thread pool freeing a Python buffer; pipeline/pack/tables.py).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from coefpack.pipeline.cli import main

from conftest import CAMPAIGN_TOML, DEMO, ROOT, write_campaign
from test_outputs import run_restricted, sandbox_digest

BOAT = ROOT / "vpp" / "boats" / "nacra17.toml"
NO_STAGES = CAMPAIGN_TOML.split("[windtunnel]")[0]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A campaign, its pack, a text file, and unreadable copies of both (mode 000 on the key file)."""
    root = tmp_path_factory.mktemp("battery")
    os.chmod(root, 0o755)
    campaign = write_campaign(root / "camp", toml=NO_STAGES, files={})
    assert main(["-q", "build", str(campaign), "--out", str(root / "pack")]) == 0
    (root / "text.txt").write_text("not a pack\n")
    (root / "userdir").mkdir()
    (root / "userdir" / "mine.txt").write_text("the user's\n")
    shutil.copytree(campaign, root / "camp-locked")
    os.chmod(root / "camp-locked" / "campaign.toml", 0)
    shutil.copytree(root / "pack", root / "pack-locked")
    os.chmod(root / "pack-locked" / "pack.json", 0)
    sailplan = root / "sailplan.csv"
    shutil.copy(DEMO / "geometry" / "sailplan.csv", sailplan)
    shutil.copy(sailplan, root / "sailplan-locked.csv")
    os.chmod(root / "sailplan-locked.csv", 0)
    return root


def readers(r: Path) -> dict[str, list[str]]:
    """Subcommand -> arguments with the place of the input it reads marked ``{}``."""
    return {
        "build": ["build", "{}", "--out", str(r / "new-pack"), "--no-cache"],
        "verify": ["verify", "{}"],
        "show": ["show", "{}"],
        "archive": ["archive", "{}", str(r / "new.zip")],
        "report": ["report", "{}", "--out", str(r / "new-report")],
        "release": ["release", "{}", "--version", "1.0.0", "--releases", str(r / "new-releases")],
        "diff": ["diff", str(r / "pack"), "{}"],
        "vpp": ["vpp", "{}", "--boat", str(BOAT), "--tws-kts", "10", "--twa-deg", "90", "--out", str(r / "polar")],
        "panel": ["panel", "{}", "--awa-deg", "25"],
    }


def inputs(r: Path, name: str) -> dict[str, Path]:
    """Kind of bad input -> path, for the input ``name`` reads."""
    if name == "build":
        return {"missing": r / "nowhere", "wrong kind": r / "pack", "a file": r / "text.txt",
                "unreadable": r / "camp-locked"}
    if name == "panel":
        return {"missing": r / "nowhere.csv", "wrong kind": r / "pack", "a file": r / "text.txt",
                "unreadable": r / "sailplan-locked.csv"}
    return {"missing": r / "nowhere", "wrong kind": r / "camp", "a file": r / "text.txt",
            "unreadable": r / "pack-locked"}


CASES = [(name, kind) for name in ("build", "verify", "show", "archive", "report", "release", "diff", "vpp", "panel")
         for kind in ("missing", "wrong kind", "a file", "unreadable")]


@pytest.mark.parametrize("name, kind", CASES)
def test_bad_input_ends_with_one_line(world, name, kind):
    path = inputs(world, name)[kind]
    args = [str(path) if a == "{}" else a for a in readers(world)[name]]
    before = sandbox_digest(world)
    done = run_restricted("-q", *args)  # unreadable only means something without root's override
    assert done.returncode == 1, (done.returncode, done.stderr[-600:])
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr[-600:]
    assert sandbox_digest(world) == before


def test_vpp_refuses_an_existing_file_as_out_before_any_solve(world, capsys):
    before = sandbox_digest(world)
    capsys.readouterr()
    code = main(["vpp", str(world / "pack"), "--boat", str(BOAT), "--tws-kts", "10", "--twa-deg", "90",
                 "--out", str(world / "text.txt")])
    out = capsys.readouterr()
    # the pack has no models: had the VPP got as far as its models, the error would say so
    assert code == 1 and out.out == "" and "refused as output" in out.err and out.err.count("\n") == 1
    assert sandbox_digest(world) == before


@pytest.mark.parametrize("target, words", [("userdir", "is a folder"), ("no/such/dir/x.zip", "does not exist")])
def test_archive_refuses_a_folder_and_a_missing_folder(world, target, words, capsys):
    before = sandbox_digest(world)
    capsys.readouterr()
    assert main(["archive", str(world / "pack"), str(world / target)]) == 1
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1
    assert sandbox_digest(world) == before and not (world / "no").exists()  # no folders made


def failing_gate_campaign(root: Path) -> Path:
    """The demo's rudder alone with a gate its fit cannot pass (R² 0.9965 < 0.99999)."""
    camp = root / "gated"
    shutil.copytree(DEMO, camp, ignore=shutil.ignore_patterns("truth"))
    text = (camp / "campaign.toml").read_text()
    head = text.split("[windtunnel]")[0]
    (camp / "campaign.toml").write_text(head + '[[foil]]\nname = "rudder"\nfile = "cfd/rudder.csv"\n\n'
                                        "[qa]\nmin_r2 = 0.99999\n")
    return camp


def test_a_failing_gate_exits_1_twenty_times_in_twenty(tmp_path):
    camp = failing_gate_campaign(tmp_path)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    codes = []
    for _ in range(20):
        done = subprocess.run([sys.executable, "-m", "coefpack.pipeline.cli", "-q", "build", str(camp),
                               "--out", str(tmp_path / "out"), "--no-cache"], capture_output=True, text=True, env=env)
        codes.append(done.returncode)
        assert "QA gate failed" in done.stderr and "terminate called" not in done.stderr, done.stderr
    assert codes == [1] * 20
    assert not (tmp_path / "out").exists()
