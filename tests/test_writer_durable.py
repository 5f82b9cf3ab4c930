"""The pack writer under SIGKILL, a second writer and concurrent readers (issue 16 item 1, writer part).

A build is killed at each moment of its write (half the files written, all
written and verified, between the two renames of the fallback, just after the
exchange) and at timed moments of a real ``coefpack build``; afterwards a
loadable pack is at ``--out`` (the old one or the new one), or, killed between
the two renames, the next run restores it, and every leftover is cleaned.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from coefpack import load_pack
from coefpack.pipeline.errors import CoefpackError, PackError
from coefpack.pipeline.pack import writer
from coefpack.pipeline.pack.reader import read_files

from conftest import CAMPAIGN_TOML, write_campaign

NO_STAGES = CAMPAIGN_TOML.split("[windtunnel]")[0]

KILLER = r"""
import os, signal, sys
from coefpack.pipeline.pack import writer

def die(*args, **kwargs):
    os.kill(os.getpid(), signal.SIGKILL)

moment = sys.argv[1]
if moment == "writing":          # half the files of the staging folder on disk
    real_write = writer.write_folder
    def write_half(files, folder):
        items = sorted(files.items())
        real_write(dict(items[: len(items) // 2]), folder)
        die()
    writer.write_folder = write_half
elif moment == "verified":       # staging complete and verified, nothing renamed yet
    writer.install = die
elif moment == "between-renames":  # the two-rename fallback, killed after the first
    writer.exchange = lambda a, b: False
    real_rename = os.rename
    def rename(a, b):
        real_rename(a, b)
        if ".old-" in str(b):
            die()
    os.rename = rename
elif moment == "exchanged":      # new pack in place, the old one not yet removed
    real_exchange = writer.exchange
    def exchange(a, b):
        real_exchange(a, b)
        die()
    writer.exchange = exchange
from coefpack.pipeline.cli import main
sys.exit(main(sys.argv[2:]))
"""


def campaign(root: Path, title: str) -> Path:
    return write_campaign(root, toml=NO_STAGES.replace('title = "Minimal campaign for ingest tests"',
                                                       f'title = "{title}"'), files={})


def cli(*args: str, moment: str | None = None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = KILLER if moment else "import sys; from coefpack.pipeline.cli import main; sys.exit(main(sys.argv[2:]))"
    return subprocess.run([sys.executable, "-c", code, moment or "-", *args], capture_output=True, text=True,
                          env=env)


def leftovers(out: Path) -> list[str]:
    return sorted(p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}."))


@pytest.fixture
def setup(tmp_path):
    old, new = campaign(tmp_path / "old", "OLD"), campaign(tmp_path / "new", "NEW")
    out = tmp_path / "out"
    assert cli("build", str(old), "--out", str(out)).returncode == 0
    return old, new, out


@pytest.mark.parametrize("moment", ["writing", "verified", "between-renames", "exchanged"])
def test_a_kill_at_any_moment_leaves_a_loadable_pack(setup, moment):
    old, new, out = setup
    done = cli("build", str(new), "--out", str(out), moment=moment)
    assert done.returncode == -signal.SIGKILL, done.stderr
    if moment == "between-renames":
        assert not out.exists() and any(".old-" in n for n in leftovers(out))  # the window the fallback has
        writer.recover(out)
        assert load_pack(out).title == "OLD"  # recovery puts the last good pack back
    else:
        assert load_pack(out).title == ("NEW" if moment == "exchanged" else "OLD")
    assert cli("build", str(new), "--out", str(out)).returncode == 0  # the next run cleans every leftover
    assert load_pack(out).title == "NEW" and leftovers(out) == []


def test_a_kill_between_renames_is_recovered_by_the_next_build(setup):
    old, new, out = setup
    assert cli("build", str(new), "--out", str(out), moment="between-renames").returncode == -signal.SIGKILL
    assert not out.exists()
    done = cli("build", str(new), "--out", str(out))  # the guard sees no target; the writer restores, then replaces
    assert done.returncode == 0, done.stderr
    assert load_pack(out).title == "NEW" and leftovers(out) == []


def test_timed_kills_of_a_real_build(setup):
    """SIGKILL a real ``coefpack build`` at moments spread over its run: old or new pack, every time."""
    old, new, out = setup
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    start = time.monotonic()
    assert cli("build", str(new), "--out", str(out)).returncode == 0
    span = time.monotonic() - start
    for i in range(8):
        title = "OLD" if i % 2 else "NEW"
        proc = subprocess.Popen([sys.executable, "-m", "coefpack.pipeline.cli", "-q", "build",
                                 str(old if i % 2 else new), "--out", str(out)], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(span * (0.5 + 0.6 * i / 7))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        if not out.exists():
            writer.recover(out)
        assert load_pack(out).title in {"OLD", "NEW", title}


def test_a_second_writer_waits_then_refuses_in_one_line(setup):
    _, _, out = setup
    files = read_files(out)
    with writer.output_lock(out):
        t0 = time.monotonic()
        with pytest.raises(CoefpackError, match="another coefpack process is writing it") as info:
            writer.write_atomic(files, out, lock_wait_s=0.3)
        assert time.monotonic() - t0 >= 0.3 and "\n" not in str(info.value)
    writer.write_atomic(files, out, lock_wait_s=0.3)  # released: the next writer goes ahead
    assert leftovers(out) == []


def test_readers_see_the_old_pack_or_the_new_one(setup, tmp_path):
    """While the pack is replaced again and again, every load gives a whole pack (never a missing one)."""
    if writer._renameat2 is None:
        pytest.fail("this Linux libc has no renameat2: readers can see a missing pack in the two-rename fallback")
    old, new, out = setup
    assert cli("build", str(new), "--out", str(tmp_path / "other")).returncode == 0
    versions = [read_files(out), read_files(tmp_path / "other")]
    stop, errors = threading.Event(), []

    def rewrite():
        i = 0
        while not stop.is_set():
            writer.write_atomic(versions[i % 2], out)
            i += 1

    thread = threading.Thread(target=rewrite)
    thread.start()
    try:
        titles = set()
        for _ in range(300):
            try:
                titles.add(load_pack(out).title)
            except PackError as exc:  # a load straddling two replaces: a manifest mismatch, never a crash
                errors.append(str(exc))
    finally:
        stop.set()
        thread.join()
    assert titles <= {"OLD", "NEW"} and titles
    # A load straddling two replaces is refused as a whole, in one line naming the pack: the manifest
    # and a file from different versions, or a file of the old version gone by the time it is read.
    # Or the folder found replaced after reading: a listing begun in the old folder as the writer deleted it.
    straddled = ("does not match", "not in the manifest", "vanished while the pack was read", "does not hold",
                 "replaced while the pack was read")
    assert all(any(w in e for w in straddled) and str(out) in e and "\n" not in e for e in errors), errors[:3]


def test_a_folder_swapped_while_it_is_read_is_refused_in_one_line(setup, tmp_path, monkeypatch):
    """The exact interleaving behind a rare failure of the test above under load: the reader lists the
    folder at the path, the writer swaps the new folder in and deletes the old one, and the reader goes
    on in a folder that is not the one it began with. It must say so, not "no manifest.json"."""
    from coefpack.pipeline.pack import reader

    old, new, out = setup
    other = tmp_path / "other"
    assert cli("build", str(new), "--out", str(other)).returncode == 0
    if not writer.exchange(other, out):   # swapped back below; only to learn whether the call exists
        pytest.skip("no renameat2(RENAME_EXCHANGE) here: the writer renames twice instead")
    writer.exchange(other, out)
    real = reader._folder_listing

    def listing_then_swap(path):
        listed = real(path)
        writer.exchange(other, out)       # the writer's install, between the reader's first look and its reads
        return listed

    monkeypatch.setattr(reader, "_folder_listing", listing_then_swap)
    with pytest.raises(PackError) as info:
        read_files(out)
    assert str(info.value) == f"{out}: replaced while the pack was read (by a rebuild?); load it again"
    monkeypatch.undo()
    assert load_pack(out).title == "NEW"  # the next load reads the pack the swap left whole
