"""The forbidden arrows of docs/architecture.md, read from the source (AST), lazy imports included.

Each test lists the offending ``file:line -> module`` so a new arrow is found at once.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Repository folder -> import name (pyproject.toml [tool.setuptools] package-dir).
PACKAGES = {"coefpack": "coefpack", "pipeline": "coefpack.pipeline", "panel": "coefpack.panel",
            "vpp": "coefpack.vpp", "synthetic": "coefpack.synthetic"}
GROUND_FLOOR = ("coefpack/errors.py", "coefpack/cli_args.py", "coefpack/_shadow.py")
READER = ("pipeline/pack/reader.py", "pipeline/pack/numerics.py", "pipeline/pack/hullcells.py", "pipeline/pack/models/*.py")
FITTING_LIBRARIES = ("scipy", "sklearn", "pandas", "cvxpy", "trimesh", "pyarrow")


def _outside_functions(tree):
    """Every node not inside a function body (``if``/``try`` blocks at module level included)."""
    todo = [tree]
    while todo:
        node = todo.pop()
        yield node
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            todo.extend(ast.iter_child_nodes(node))


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    parts[0] = PACKAGES[parts[0]]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def imports(path: Path, *, module_level_only: bool = False, as_module: str | None = None):
    """``(line, absolute module)`` of every import in ``path``; bare folder names
    (``import pipeline``) are mapped to their import name too, so they cannot slip past."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    name = as_module or module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in (_outside_functions(tree) if module_level_only else ast.walk(tree)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                yield node.lineno, ".".join(base + ([node.module] if node.module else []))
            else:
                yield node.lineno, node.module or ""


def offending(files, forbidden, *, module_level_only: bool = False, as_module: str | None = None):
    out = []
    for path in files:
        for line, mod in imports(path, module_level_only=module_level_only, as_module=as_module):
            if any(mod == f or mod.startswith(f + ".") for f in forbidden):
                out.append(f"{path.name if as_module else path.relative_to(ROOT)}:{line} -> {mod}")
    return out


def files(*patterns):
    found = sorted({p for pattern in patterns for p in ROOT.glob(pattern)})
    assert found, f"no files match {patterns}"
    return found


def test_module_names_follow_the_package_map():
    assert module_name(ROOT / "panel" / "solver.py") == "coefpack.panel.solver"
    assert module_name(ROOT / "pipeline" / "pack" / "__init__.py") == "coefpack.pipeline.pack"


def test_the_scan_sees_lazy_and_relative_imports(tmp_path):
    # A probe read as a module of panel/: a relative import two levels up, inside a function.
    probe = tmp_path / "probe.py"
    probe.write_text("def f():\n    from ..pipeline import build\n    import pipeline.cli\n", encoding="utf-8")
    found = offending([probe], ("coefpack.pipeline", "pipeline"), as_module="coefpack.panel.probe")
    assert found == ["probe.py:2 -> coefpack.pipeline", "probe.py:3 -> pipeline.cli"]


def test_panel_imports_nothing_from_the_pipeline():
    assert offending(files("panel/**/*.py"), ("coefpack.pipeline", "pipeline")) == []


@pytest.mark.parametrize("path", GROUND_FLOOR)
def test_ground_floor_imports_no_part_of_coefpack(path):
    parts = ("coefpack.pipeline", "coefpack.panel", "coefpack.vpp", "coefpack.synthetic",
             "pipeline", "panel", "vpp", "synthetic")
    assert offending(files(path), parts) == []


def test_module_level_scan_skips_function_bodies_only(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("try:\n    import pandas\nexcept ImportError:\n    pass\n"
                     "def f():\n    import scipy\n", encoding="utf-8")
    found = offending([probe], FITTING_LIBRARIES, module_level_only=True,
                      as_module="coefpack.pipeline.pack.probe")
    assert found == ["probe.py:2 -> pandas"]


def test_pack_reader_imports_no_fitting_library_at_module_level():
    assert offending(files(*READER), FITTING_LIBRARIES, module_level_only=True) == []


# -- the forbidden arrows of docs/architecture.md, static and lazy imports alike ------------------
PLUGINS = ("panel/cli.py", "vpp/cli.py", "pipeline/report/cli.py", "pipeline/design/*.py")
# What the VPP may read of the pipeline: the public reader and the error family, nothing that fits.
VPP_MAY_IMPORT = ("coefpack.pipeline.pack.reader", "coefpack.pipeline.pack.numerics", "coefpack.pipeline.pack.sample",
                  "coefpack.pipeline.pack.models", "coefpack.pipeline.errors", "coefpack.pipeline.outputs")


def test_the_pipeline_never_imports_the_vpp():
    assert offending(files("pipeline/**/*.py"), ("coefpack.vpp", "vpp")) == []


def test_panel_never_imports_the_vpp():
    assert offending(files("panel/**/*.py"), ("coefpack.vpp", "vpp")) == []


@pytest.mark.parametrize("path", PLUGINS)
def test_plugins_do_not_import_back_from_the_cli_that_loads_them(path):
    # pipeline/cli.py imports every plugin of PLUGINS; an import back is a loop.
    assert offending(files(path), ("coefpack.pipeline.cli",)) == []


def test_the_vpp_reads_packs_only_through_the_public_reader():
    found = [f"{p.relative_to(ROOT)}:{line} -> {mod}" for p in files("vpp/**/*.py") for line, mod in imports(p)
             if mod.startswith("coefpack.pipeline") and not any(mod == a or mod.startswith(a + ".")
                                                               for a in VPP_MAY_IMPORT)]
    assert found == []


def _private_names_read_across_modules(path: Path) -> list[str]:
    """``from project import _name`` and ``module_alias._name`` where the alias is a project module."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    where = path.relative_to(ROOT) if ROOT in path.parents else path.name
    project_aliases, out = set(), []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith("coefpack")):
            for alias in node.names:
                if alias.name.startswith("_") and not alias.name.startswith("__"):
                    out.append(f"{where}:{node.lineno} imports {alias.name}")
                project_aliases.add(alias.asname or alias.name)
    for node in ast.walk(tree):
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.attr.startswith("_")
                and not node.attr.startswith("__")
                and (node.value.id in project_aliases or node.value.id == "pack")):
            out.append(f"{where}:{node.lineno} reads {node.value.id}.{node.attr}")
    return out


def test_no_private_names_are_read_across_modules():
    found = [hit for p in files("coefpack/*.py", "pipeline/**/*.py", "panel/**/*.py", "vpp/**/*.py")
             for hit in _private_names_read_across_modules(p)]
    assert found == []


def test_the_private_name_scan_sees_both_forms(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("from .pack.reader import _read_files\nfrom .stages import aero\n"
                     "def f(pack):\n    return pack._files, aero._twist_doc, pack.files\n", encoding="utf-8")
    assert _private_names_read_across_modules(probe) == [
        "probe.py:1 imports _read_files", "probe.py:4 reads pack._files", "probe.py:4 reads aero._twist_doc"]


def test_pack_table_needs_pyarrow_but_not_pandas(tmp_path):
    # A child interpreter in which pandas cannot be imported reads a table of a minimal pack.
    import subprocess
    import sys

    code = ("import sys\n"
            "class NoPandas:\n"
            "    def find_spec(self, name, path=None, target=None):\n"
            "        if name.split('.')[0] == 'pandas':\n"
            "            raise ModuleNotFoundError(f'No module named {name!r}', name=name)\n"
            "sys.meta_path.insert(0, NoPandas())\n"
            "import pyarrow as pa, pyarrow.parquet as pq\n"
            "from coefpack.pipeline.pack.reader import Pack\n"
            "sink = pa.BufferOutputStream(); pq.write_table(pa.table({'u_mps': [1.5, 2.5]}), sink)\n"
            "files = {'pack.json': b'{\"format_version\": \"1.0\", \"pack_version\": \"0\", \"campaign\": "
            "{\"name\": \"c\", \"title\": \"t\", \"synthetic\": true}, \"boat\": {}, \"units\": {}, "
            "\"provenance\": {}, \"missing\": [], \"models\": [], \"qa\": [], "
            "\"tables\": [{\"name\": \"t\", \"file\": \"tables/t.parquet\"}]}', "
            "'manifest.json': b'{}', 'tables/t.parquet': sink.getvalue().to_pybytes()}\n"
            "print(Pack(files, 'probe').table('t').column('u_mps').to_pylist())\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[1.5, 2.5]"


# -- the stage table and the model-family table (pipeline/stages, pipeline/pack/models) ---------------
def test_stage_table_runs_every_stage_after_the_stages_it_needs():
    from coefpack.pipeline.stages import STAGE_NAMES, STAGES

    for i, stage in enumerate(STAGES):
        assert set(stage.needs) <= set(STAGE_NAMES[:i]), f"{stage.name} runs before what it needs"
    assert len(set(STAGE_NAMES)) == len(STAGES)


def test_every_stage_module_exists_and_every_model_stage_has_a_reader_family():
    from importlib.util import find_spec

    from coefpack.pipeline.pack.models import FAMILY
    from coefpack.pipeline.stages import STAGES

    assert [s.module for s in STAGES if find_spec(s.module) is None] == []
    # twist and panel_sweep make QA documents only (their numbers feed aero and sweeps); every other
    # stage makes models some reader must load.
    assert sorted(s.family for s in STAGES if s.family not in FAMILY) == ["panel_sweep", "twist"]
    assert sorted(FAMILY) == sorted(s.family for s in STAGES if s.family not in ("panel_sweep", "twist"))


def test_family_table_agrees_with_each_reader_module():
    from importlib import import_module

    from coefpack.pipeline.pack.models import FAMILIES

    for row in FAMILIES:
        module = import_module(f"coefpack.pipeline.pack.models.{row.module}")
        assert callable(row.reader_class().from_dict)
        # The version the table promises is the one the reader module checks.
        constant = {"version": "SUPPORTED_VERSION", "form_version": "FORM_VERSION"}.get(row.version_field)
        assert (getattr(module, constant) if constant else None) == row.supported_version, row.family


def test_family_table_refuses_an_unknown_family_by_name():
    from coefpack.pipeline.pack.models import family_of

    assert family_of("foil/rudder").key("rudder") == "foil/rudder"
    assert family_of("hull").key() == "hull"
    with pytest.raises(KeyError, match="no reader for model family 'keel'"):
        family_of("keel/fin")


def test_pack_schema_knows_exactly_the_families_of_the_table():
    import json

    from coefpack.pipeline.pack.models import FAMILY

    schema = json.loads((ROOT / "pipeline" / "pack" / "schema" / "pack-v1.schema.json").read_text(encoding="utf-8"))
    kinds = [node["kind"]["enum"] for node in _walk_json(schema) if isinstance(node.get("kind"), dict)
             and "enum" in node["kind"]]
    assert kinds and all(sorted(k) == sorted(FAMILY) for k in kinds)


def _walk_json(node):
    if isinstance(node, dict):
        yield node
        for value in node.values():
            yield from _walk_json(value)
    elif isinstance(node, list):
        for value in node:
            yield from _walk_json(value)


@pytest.mark.parametrize("family, doc, match", [
    ("foil", {"kind": "hull"}, "not a 'foil' model document"),
    ("foil", {"kind": "foil", "version": 2}, "foil model version 2 is not one this reader reads"),
    ("hull", {"kind": "hull", "version": "1"}, "hull model version '1' is not one this reader reads"),
    ("hull", {"kind": "hull", "version": True}, "hull model version True"),
    ("surface", {"kind": "surface"}, "surface model form_version None"),
    ("surface", {"kind": "surface", "form_version": 0}, "surface model form_version 0"),
    ("aero", {"kind": "foil"}, "not a 'aero' model document"),
])
def test_one_header_check_refuses_every_bad_header(family, doc, match):
    from coefpack.pipeline.pack.models import FAMILY

    with pytest.raises(ValueError, match=match):
        FAMILY[family].check_header(doc)
    with pytest.raises(ValueError, match=match):  # and each reader runs that same check
        FAMILY[family].reader_class().from_dict(doc)


def test_one_header_check_accepts_documents_older_than_their_version_field():
    from coefpack.pipeline.pack.models import FAMILY

    for family in ("foil", "hull"):
        FAMILY[family].check_header({"kind": family})          # written before "version" existed
        FAMILY[family].check_header({"kind": family, "version": 1})
    FAMILY["surface"].check_header({"kind": "surface", "form_version": 1})
    FAMILY["aero"].check_header({"kind": "aero"})
