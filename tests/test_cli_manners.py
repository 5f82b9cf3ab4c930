"""CLI manners (issue 17 item 2): --version, -q/-v anywhere, quiet verify, --json, one list syntax, plain help."""

from __future__ import annotations

import argparse
import json
from importlib.metadata import version
from pathlib import Path

import pytest

from coefpack.pipeline.cli import main, make_parser

RELEASE = Path(__file__).resolve().parents[1] / "fits" / "releases" / "nacra17-demo" / "1.0.0"


def subcommands(parser):
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))


def every_parser(parser, prefix="coefpack"):
    """``(name, parser)`` of every subcommand, nested ones (``cache prune``) included."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield f"{prefix} {name}", sub
                yield from every_parser(sub, f"{prefix} {name}")


def test_version_prints_the_installed_distribution_version(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out == f"coefpack {version('coefpack')}\n"


@pytest.mark.parametrize("flag, dest", [("-q", "quiet"), ("--quiet", "quiet"), ("-v", "verbose")])
def test_verbosity_is_accepted_before_and_after_every_subcommand(flag, dest):
    parser = make_parser()
    before = parser.parse_args([flag, "verify", "p"])
    after = parser.parse_args(["verify", "p", flag])
    plain = parser.parse_args(["verify", "p"])
    assert getattr(before, dest) is True and getattr(after, dest) is True and getattr(plain, dest) is False
    for name, sub in every_parser(parser):
        options = {s for a in sub._actions for s in a.option_strings}
        assert {"-q", "-v"} <= options, name


def test_quiet_verify_prints_only_its_result_line(capsys):
    assert main(["verify", str(RELEASE), "-q"]) == 0
    assert capsys.readouterr().out == f"{RELEASE}: verified\n"
    assert main(["verify", str(RELEASE)]) == 0
    loud = capsys.readouterr().out.splitlines()
    assert len(loud) >= 5 and all(line.startswith("ok  ") for line in loud[:-1])


def test_verify_json_lists_what_was_checked(capsys):
    assert main(["verify", str(RELEASE), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["verified"] is True and doc["pack"] == str(RELEASE)
    assert any(line == "6 models load" for line in doc["checked"])


def test_every_argument_has_a_help_text_without_rest_markup():
    parser = make_parser()
    assert "``" not in parser.description
    for name, sub in every_parser(parser):
        for action in sub._actions:
            assert action.help and "``" not in action.help, (name, action.dest)
    for choice in subcommands(parser)._choices_actions:
        assert choice.help and "``" not in choice.help, choice.dest


def test_lists_are_space_separated_everywhere_and_the_comma_form_is_refused(capsys):
    parser = make_parser()
    assert parser.parse_args(["diff", "a", "b", "--tws-kts", "8", "12"]).tws_kts == [8.0, 12.0]
    assert parser.parse_args(["diff", "a", "b"]).tws_kts == [8.0, 12.0, 16.0]
    with pytest.raises(SystemExit) as done:
        parser.parse_args(["diff", "a", "b", "--tws-kts", "8,12"])
    assert done.value.code == 2
    assert "lists are space-separated (--tws-kts 8 12 16), not '8,12'" in capsys.readouterr().err
    for name, sub in every_parser(parser):
        for action in sub._actions:
            if action.dest in ("tws_kts", "twa_deg"):  # the list options of every command
                assert action.nargs in ("+", "*"), (name, action.dest)


BOAT = Path(__file__).resolve().parents[1] / "vpp" / "boats" / "nacra17.toml"


def test_vpp_json_and_quiet(tmp_path, capsys):
    args = ["vpp", str(RELEASE), "--boat", str(BOAT), "--tws-kts", "10", "--twa-deg", "90", "--workers", "1"]
    assert main([*args, "--out", str(tmp_path / "a"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    (point,) = doc["points"]
    assert point["tws_kts"] == 10.0 and point["twa_deg"] == 90.0 and point["feasible"] is True
    csv_lines = (tmp_path / "a" / "polar.csv").read_text().splitlines()
    header, row = csv_lines[0].split(","), csv_lines[1].split(",")
    assert float(row[header.index("u_kts")]) == point["u_kts"]  # the JSON is the table, not a summary of it
    assert sorted(doc["written"]) == sorted(str(p) for p in (tmp_path / "a").iterdir())
    assert main([*args, "--out", str(tmp_path / "b"), "-q"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("1 points: 1 feasible")


def test_progress_executor_ticks_once_per_point_and_keeps_the_order():
    import io

    from coefpack.vpp.cli import ProgressExecutor

    stream = io.StringIO()
    bar = ProgressExecutor(None, enabled=True, file=stream)
    assert list(bar.map(lambda a: a * a, [3, 1, 2])) == [9, 1, 4]
    assert "0/3" in stream.getvalue()  # the bar knows the number of points from the start
    silent = io.StringIO()
    assert list(ProgressExecutor(None, enabled=False, file=silent).map(abs, [-1])) == [1] and not silent.getvalue()


@pytest.mark.parametrize("line, expected", [("coefpack ver", {"verify"}), ("coefpack vpp --tw", {"--tws-kts", "--twa-deg"}),
                                            ("coefpack cache p", {"prune"})])
def test_shell_completion_offers_subcommands_and_options(tmp_path, line, expected):
    import os
    import subprocess
    import sys

    out = tmp_path / "completions"
    env = dict(os.environ, _ARGCOMPLETE="1", COMP_LINE=line, COMP_POINT=str(len(line)),
               _ARGCOMPLETE_STDOUT_FILENAME=str(out))
    done = subprocess.run([sys.executable, "-m", "coefpack.pipeline.cli"], env=env, capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert {w.strip() for w in out.read_text().split("\x0b")} == expected
