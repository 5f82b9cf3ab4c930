"""Usage errors are one line (issue 16): ``coefpack: error: ...``, exit 2, for every subcommand."""

from __future__ import annotations

import pytest

from coefpack.pipeline.cli import main

from conftest import run_cli

USAGE = [
    ([], "the following arguments are required: command"),
    (["bogus"], "invalid choice: 'bogus'"),
    (["build"], "build: the following arguments are required: campaign_dir"),
    (["build", "x", "--nonsense"], "unrecognized arguments: --nonsense"),
    (["verify"], "verify: the following arguments are required: pack"),
    (["archive", "x"], "archive: the following arguments are required: out"),
    (["cache"], "cache: the following arguments are required: cache_command"),
    (["cache", "prune", "--max-mb", "x"], "cache prune: argument --max-mb: must be a number, not x"),
    (["cache", "prune", "--max-mb", "nan"], "must be finite, not nan"),
    (["-q", "-v", "verify", "x"], "not allowed with argument"),
    (["panel"], "panel: the following arguments are required"),
    (["vpp", "x"], "vpp: the following arguments are required"),
    (["release", "x"], "release: the following arguments are required: --version"),
]


@pytest.mark.parametrize("argv,message", USAGE, ids=[" ".join(a) or "(none)" for a, _ in USAGE])
def test_usage_error_is_one_line_with_exit_2(capsys, argv, message):
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert exit_info.value.code == 2
    assert len(lines) == 1 and lines[0].startswith("coefpack: error: ") and message in lines[0], err
    assert lines[0].endswith("-h')")  # says where the full usage is


def test_usage_error_in_a_fresh_interpreter():
    result = run_cli("build", "--out")
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("coefpack: error: build: argument --out")


def test_help_still_prints_the_usage(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["cache", "prune", "-h"])
    assert exit_info.value.code == 0 and "--max-mb" in capsys.readouterr().out
