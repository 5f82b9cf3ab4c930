"""Every script in examples/ runs against a real pack and prints what its docstring promises."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import ROOT, run_blocked

EXAMPLES = ROOT / "examples"


def run_example(name: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True,
                          cwd=ROOT)


def test_every_example_is_tested():
    assert {p.name for p in EXAMPLES.glob("*.py")} == set(CHECKS)


CHECKS = {
    "vpp_inner_loop.py": ("board drag N", "refused as expected"),
    "design_next_runs.py": ("covariance reduction: designed",),
    "polar_with_bands.py": ("+-", "of the variance from the"),
    "compare_releases.py": ("-> nacra17-demo 0.0.0-unreleased", "same (identical values)"),
}


ARGS = {"compare_releases.py": lambda build: (str(build), str(build))}  # a pack against itself: same


@pytest.mark.parametrize("name", sorted(CHECKS))
def test_example_runs(demo_build, name):
    r = run_example(name, *ARGS.get(name, lambda build: (str(build),))(demo_build))
    assert r.returncode == 0, r.stderr
    for text in CHECKS[name]:
        assert text in r.stdout


def test_vpp_loop_needs_numpy_only(demo_build):
    code = (f"import runpy, sys; sys.argv = ['x', {str(demo_build)!r}]; "
            f"runpy.run_path({str(EXAMPLES / 'vpp_inner_loop.py')!r}, run_name='__main__')")
    r = run_blocked(code, {"scipy", "sklearn", "pandas", "pyarrow", "cvxpy", "trimesh", "jsonschema"})
    assert r.returncode == 0, r.stderr
