"""The output guard: every writing command refuses, before any work, a target that is not its own output.

Each command x each kind of wrong target: exit 1, one line on stderr, no
traceback, and the whole sandbox (files, folders, modes) unchanged.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from coefpack.pipeline.cli import main
from coefpack.pipeline.outputs import KINDS, OutputRefused, check_target

from conftest import CAMPAIGN_TOML, ROOT, write_campaign

BOAT = ROOT / "vpp" / "boats" / "nacra17.toml"
NO_STAGES = CAMPAIGN_TOML.split("[windtunnel]")[0]  # boat and campaign only: builds in a blink


def sandbox_digest(root: Path) -> dict[str, str]:
    """Every entry below ``root``: its kind, mode and (files) SHA-256, so a new empty folder counts too."""
    out = {}
    for p in sorted(root.rglob("*")):
        st = p.lstat()
        what = hashlib.sha256(p.read_bytes()).hexdigest() if stat.S_ISREG(st.st_mode) else "dir"
        out[p.relative_to(root).as_posix()] = f"{stat.filemode(st.st_mode)} {what}"
    return out


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    root = tmp_path_factory.mktemp("guard")
    os.chmod(root, 0o755)
    campaign = write_campaign(root / "raw" / "mini", toml=NO_STAGES, files={})
    assert main(["-q", "build", str(campaign), "--out", str(root / "pack")]) == 0
    (root / "fits" / "releases").mkdir(parents=True)
    assert main(["-q", "release", str(root / "pack"), "--version", "1.0.0",
                 "--releases", str(root / "fits" / "releases"), "--campaign-dir", str(campaign)]) == 0
    (root / "README.md").write_text("the user's own file\n")
    (root / "mydir").mkdir()
    (root / "mydir" / "notes.txt").write_text("the user's own notes\n")
    (root / "readonly").mkdir()
    (root / "readonly" / "keep.txt").write_text("keep\n")
    os.chmod(root / "readonly", 0o555)
    return root


WRONG_TARGETS = {  # name -> path below the sandbox, and the words the refusal must hold
    "existing file": ("README.md", "is a file"),
    "user folder": ("mydir", "not this command's to replace"),
    "fits folder": ("fits", "fits folder"),
    "campaign folder": ("raw/mini", "campaign folder"),
    "release folder": ("fits/releases/mini/1.0.0", "releases"),
    "new path in releases": ("fits/releases/mini/9.9.9", "releases"),
    "inside a pack": ("pack/sub", "inside the pack"),
    "nonexistent parent": ("no/such/folder/out", "does not exist"),
}


def command(name: str, root: Path, target: Path) -> list[str]:
    pack = str(root / "pack")
    return {
        "build": ["build", str(root / "raw" / "mini"), "--out", str(target), "--no-cache"],
        "report": ["report", pack, "--out", str(target)],
        "archive": ["archive", pack, str(target)],
        "diff": ["diff", pack, pack, "--out", str(target)],
        "vpp": ["vpp", pack, "--boat", str(BOAT), "--tws-kts", "10", "--twa-deg", "90", "--out", str(target)],
    }[name]


COMMANDS = ("build", "report", "archive", "diff", "vpp")


@pytest.mark.parametrize("case", sorted(WRONG_TARGETS))
@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_refuses_every_wrong_target(sandbox, name, case, capsys):
    rel, words = WRONG_TARGETS[case]
    if name == "archive" and case == "existing file":
        words = "not a pack archive"
    if name == "archive" and case == "user folder":
        words = "is a folder"
    before = sandbox_digest(sandbox)
    capsys.readouterr()
    assert main(["-q", *command(name, sandbox, sandbox / rel)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(sandbox / rel) in err[0] and words in err[0], err
    assert sandbox_digest(sandbox) == before


def without_dac_override(args: list[str]) -> list[str]:
    """Run as root without the capability to ignore file modes, so a 0555 folder is read-only to it."""
    if os.geteuid() != 0:
        return args
    assert shutil.which("setpriv"), "running as root: setpriv (util-linux) is needed to drop CAP_DAC_OVERRIDE"
    return ["setpriv", "--bounding-set", "-dac_override,-dac_read_search", "--inh-caps",
            "-dac_override,-dac_read_search", *args]


def run_restricted(*args: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    return subprocess.run(without_dac_override([sys.executable, "-m", "coefpack.pipeline.cli", *args]),
                          capture_output=True, text=True, env=env)


@pytest.mark.parametrize("name", COMMANDS + ("release",))
def test_read_only_parent_is_refused_before_any_work(sandbox, name):
    target = sandbox / "readonly" / "out"
    args = (["release", str(sandbox / "pack"), "--version", "2.0.0", "--releases", str(target)]
            if name == "release" else command(name, sandbox, target))
    before = sandbox_digest(sandbox)
    done = run_restricted("-q", *args)
    assert done.returncode == 1, done.stderr
    assert done.stderr.count("\n") == 1 and "not writable" in done.stderr and "Traceback" not in done.stderr
    assert sandbox_digest(sandbox) == before


@pytest.mark.parametrize("rel, words", [("README.md", "must be a folder"), ("raw/mini", "campaign or a pack"),
                                        ("pack", "campaign or a pack"), ("no/such/folder", "does not exist")])
def test_release_refuses_a_wrong_releases_folder(sandbox, rel, words, capsys):
    before = sandbox_digest(sandbox)
    capsys.readouterr()
    assert main(["-q", "release", str(sandbox / "pack"), "--version", "2.0.0", "--releases", str(sandbox / rel)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert sandbox_digest(sandbox) == before


def test_own_earlier_output_is_replaced(sandbox, tmp_path, capsys):
    """The other half of the rule: each command rewrites what it wrote before (and modes are 0755/0644)."""
    work = tmp_path / "work"
    work.mkdir()
    for name, target in (("build", work / "pack"), ("report", work / "report"), ("archive", work / "a.zip"),
                         ("diff", work / "diff")):
        for _ in range(2):  # the second run replaces the first one's output
            assert main(["-q", *command(name, sandbox, target)]) in (0, 3 if name == "diff" else 0)
        paths = [target, *target.rglob("*")] if target.is_dir() else [target]
        modes = {stat.S_IMODE(p.stat().st_mode) for p in paths}
        assert modes <= {0o755, 0o644} and (target.is_dir() or modes == {0o644}), (name, modes)
    assert not [p.name for p in work.iterdir() if p.name.startswith(".")]  # no staging, lock or old copy left
    polar = work / "polar"
    polar.mkdir()
    (polar / "polar.csv").write_text("tws_kts\n")
    assert check_target(polar, "polar") == polar
    (polar / "mine.txt").write_text("mine\n")
    with pytest.raises(OutputRefused, match="not a polar folder"):
        check_target(polar, "polar")


def test_modes_follow_the_umask(sandbox, tmp_path):
    old = os.umask(0o027)
    try:
        assert main(["-q", "build", str(sandbox / "raw" / "mini"), "--out", str(tmp_path / "p"), "--no-cache"]) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "p").stat().st_mode) == 0o750
    assert {stat.S_IMODE(p.stat().st_mode) for p in (tmp_path / "p").rglob("*")} == {0o640}


def test_a_release_or_a_damaged_release_is_never_rebuilt_over(sandbox, tmp_path):
    """A copy of a release outside fits/releases, intact or with pack.json broken, is not a build's."""
    copy = tmp_path / "copy"
    shutil.copytree(sandbox / "fits" / "releases" / "mini" / "1.0.0", copy)
    with pytest.raises(OutputRefused, match="released pack"):
        check_target(copy, "pack")
    (copy / "pack.json").write_text("{ damaged")
    with pytest.raises(OutputRefused, match="not a pack folder"):
        check_target(copy, "pack")
    assert set(KINDS) == {"pack", "report", "diff", "polar", "archive", "cases"}


@pytest.mark.parametrize("rel, words", [("fits/releases/cache", "releases"), ("raw/mini/cache", "campaign folder"),
                                        ("README.md", "must be a folder"), ("fits", "fits folder")])
def test_build_refuses_a_stage_cache_where_it_may_not_write(sandbox, tmp_path, rel, words, capsys):
    before = sandbox_digest(sandbox)
    capsys.readouterr()
    assert main(["-q", "build", str(sandbox / "raw" / "mini"), "--out", str(tmp_path / "p"),
                 "--cache", str(sandbox / rel)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert sandbox_digest(sandbox) == before and not (tmp_path / "p").exists()
