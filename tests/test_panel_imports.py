"""Start-up cost of the command line: what building the parser and `coefpack panel` import.

Each check runs in a fresh interpreter (a subprocess) and reads ``sys.modules``
at the end, so an import moved back to a module's top level fails here.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CSV = ROOT / "raw_data" / "nacra17-demo" / "geometry" / "sailplan.csv"
HEAVY = ("scipy", "pandas", "pyarrow", "sklearn", "cvxpy", "trimesh", "matplotlib", "jsonschema")


def loaded_after(code: str, watched=HEAVY) -> set:
    """Modules of the packages ``watched`` (submodules included) loaded once ``code`` ran."""
    probe = (f"import sys\n{code}\nimport json\n"
             "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
             f"{tuple(watched)!r} or m in {tuple(watched)!r})))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT,
                         check=True).stdout
    return set(json.loads(out.splitlines()[-1]))


def test_building_the_parser_imports_nothing_heavy():
    code = "import coefpack.pipeline.cli as cli\ncli.make_parser()"
    assert loaded_after(code) == set()


def test_the_version_is_read_on_first_use_only():
    # importlib.metadata costs each command-line start 30-130 ms; only a build records the version.
    assert loaded_after("import coefpack.pipeline.cli as cli\ncli.make_parser()",
                        watched=("importlib.metadata",)) == set()
    from importlib.metadata import version

    import coefpack

    assert coefpack.__version__ == version("coefpack")


def test_a_one_shot_panel_run_imports_no_scipy_and_no_numba():
    # One onset solves through numpy's inverse (solver.InverseFactors), the incidence matrices are
    # numpy's (lattice.Incidence), and 3 x 8 panels per sail stay on numpy's kernels.
    code = ("import coefpack.pipeline.cli as cli\n"
            f"assert cli.main(['panel', {str(CSV)!r}, '--awa-deg', '25', '--n-chord', '3', "
            "'--n-span', '8']) == 0")
    assert loaded_after(code, watched=HEAVY + ("numba", "llvmlite")) == set()


def test_a_trim_still_finds_its_root_finder():
    code = ("import coefpack.pipeline.cli as cli\n"
            f"assert cli.main(['panel', {str(CSV)!r}, '--awa-deg', '25', '--cl', '1.2', '--n-chord', "
            "'3', '--n-span', '8']) == 0")
    assert "scipy.optimize" in loaded_after(code)
