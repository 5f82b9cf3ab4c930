"""Shared fixtures: a small valid campaign that tests can break in one place."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "raw_data" / "nacra17-demo"

CAMPAIGN_TOML = """\
[campaign]
name = "mini"
title = "Minimal campaign for ingest tests"
synthetic = true

[boat]
E_m = 2.5
P_m = 8.7
I_m = 6.6
J_m = 1.8
geometric_span_m = 9.86
rho_air_kgm3 = 1.25
rho_water_kgm3 = 1000.0

[windtunnel]
files = ["windtunnel/upwind.csv"]
model_scale = 5.6
linear_awa_deg = [10.0, 25.0]

[[foil]]
name = "daggerboard"
file = "cfd/daggerboard.csv"

[hull]
file = "cfd/hull.csv"

[sailplan]
file = "geometry/sailplan.csv"
twist_deg = [0.0, 20.0]
mirror_z_m = 0.0

[[sailplan.sail_set]]
name = "upwind"
surfaces = ["main"]

[[sweep]]
name = "bem-sails"
file = "bem/sails.csv"
inputs = ["awa_deg", "m_tv"]
outputs = ["cfx", "cmx"]
reference_area_m2 = 16.8
reference_length_m = 4.1
independent = true
"""

FILES = {
    "windtunnel/upwind.csv": (
        "# balance export\n"
        "point_id,awa_deg,aws_mps,fd_n,fl_n,fs_n,md_nm,ml_nm,ms_nm\n"
        "p1,10,7.0,1.1,8.0,0.05,3.1,-0.4,0.2\n"
        "p2,15,7.0,1.4,10.5,0.06,4.0,-0.5,0.3\n"
        "p3,20,7.0,1.9,12.0,0.04,4.6,-0.6,0.3\n"),
    "cfd/daggerboard.csv": (
        "case_id,u_kts,leeway_rad,pitch_deg,fly_m,lift_n,drag_n,side_n,converged\n"
        "c1,10,0.0349065850398866,2,0.1,1200,80,400,true\n"
        "c2,12,0.0523598775598299,3,0.2,1500,95,500,true\n"
        "c3,14,0.0174532925199433,1,0.3,900,70,300,false\n"),
    "cfd/hull.csv": (
        "case_id,u_mps,buoyancy_m3,resistance_n\n"
        "h1,3,0.1,60\nh2,3,0.2,110\nh3,6,0.1,150\nh4,6,0.2,260\n"),
    "geometry/sailplan.csv": (
        "surface,x_le_m,y_le_m,z_le_m,x_te_m,y_te_m,z_te_m\n"
        "main,0,0,1.0,-2.5,0.3,1.0\nmain,0,0,9.0,-1.0,0.2,9.0\n"),
    "bem/sails.csv": (
        "awa_deg,m_tv,cfx,cmx\n20,0,0.3,0.5\n20,1,0.35,0.55\n30,0,0.4,0.6\n30,1,0.45,0.65\n"),
}


def write_campaign(root: Path, toml: str = CAMPAIGN_TOML, files: dict | None = None) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    (root / "campaign.toml").write_text(toml, encoding="utf-8")
    for rel, text in (FILES if files is None else files).items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    return root


@pytest.fixture
def mini_campaign(tmp_path) -> Path:
    return write_campaign(tmp_path / "mini")


def tree_digest(folder: Path) -> dict[str, str]:
    """Relative path -> SHA-256 of every file below ``folder`` (empty if absent)."""
    if not folder.exists():
        return {}
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``coefpack`` in a fresh interpreter, as a user would."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    return subprocess.run([sys.executable, "-m", "coefpack.pipeline.cli", *args], capture_output=True,
                          text=True, cwd=cwd, env=env)


BLOCKER = """
import sys
class _Block:
    def find_spec(self, name, path=None, target=None):
        if name.split('.')[0] in {blocked!r}:
            # as a package that is not installed: ModuleNotFoundError naming it (the CLI names the extra)
            raise ModuleNotFoundError('No module named ' + repr(name) + ' (blocked for this test)', name=name)
sys.meta_path.insert(0, _Block())
"""


def run_blocked(code: str, blocked: set[str], cwd: Path | None = None) -> subprocess.CompletedProcess:
    """Run ``code`` in a fresh interpreter where the ``blocked`` top-level packages cannot be imported."""
    return subprocess.run([sys.executable, "-c", BLOCKER.format(blocked=sorted(blocked)) + code],
                          capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="session")
def demo_build(tmp_path_factory) -> Path:
    """The demo campaign built once per test session, from raw_data/ with an empty cache.

    Every test that needs a real pack shares this build (the sweep stage alone
    costs a minute of CPU), and because its cache starts empty it is a true
    rebuild of the committed raw data at the current code.
    """
    from coefpack.pipeline.build import build_campaign

    root = tmp_path_factory.mktemp("demo")
    out, _ = build_campaign(DEMO, out_dir=root / "nacra17-demo", cache_dir=root / "cache")
    return out


def with_qa(toml_text: str, qa_block: str) -> str:
    """``toml_text`` with its ``[qa]`` gates (the last sections of the demo's campaign.toml) replaced."""
    head = toml_text.split("\n[qa]", 1)[0].rstrip("\n")
    return head + "\n\n" + qa_block.strip("\n") + "\n"
