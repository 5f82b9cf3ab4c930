"""AVL 3.32 reference numbers for the sails of ``bench/asb_sail_reference.py`` (issue 18 item 2).

    AVL_EXE=/path/to/avl .venv/bin/python bench/avl_sail_reference.py   (writes tests/data/panel_sail_avl_reference.json)

AVL (M. Drela and H. Youngren, Athena Vortex Lattice 3.32, GPL) is not a Python package;
it was built here from the RobotLocomotion/avl mirror of the 3.32 sources with Debian's
gfortran (``cmake .. && make``, docs/panel.md says how). Each case of the AeroSandbox
script is written as an AVL geometry in AeroSandbox's axes (``AVL (x, y, z) = coefpack
(-x, z, y)``, ``IYsym = 1``: the plane ``y = 0`` is the water's image plane), with one
section at every spanwise node of coefpack's lattice (as the AeroSandbox script does),
``Ainc`` the local twist (nose-up positive), NACA ``m500`` camber lines, cosine spacing both ways, ``Sref`` twice the sail's
trapezoid area (the image's half included, as for AeroSandbox).

AVL keeps its lattice on flat chord lines along x and puts incidence and camber into
the normals only (``amake.f``: ``RV = RLE + XVR*CHORD`` along x, ``ENC`` rotated by
``AINC - atan(SLOPEC)``); its legs run along x. Recorded per lattice: at the fixed angle
``CLtot`` (Kutta-Joukowski on the bound legs), ``CDff`` (Trefftz plane) and ``z_ce`` (the
strips' lift-weighted height, ``sum y cl area / sum cl area``); the
same trimmed to ``CL_TARGET`` with AVL's own constraint (``A C 1``). Each is extrapolated
with the AeroSandbox script's rule. Output is deterministic.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from asb_reference import richardson  # noqa: E402
from asb_sail_reference import (ALPHA_MID_DEG, CASES, CL_TARGET, JIB, LEVELS, SAIL, alpha_deg,  # noqa: E402
                                sail_sections)

OUT = ROOT / "tests" / "data" / "panel_sail_avl_reference.json"


def _surface(surface, camber: float, n_chord: int, n_span: int) -> str:
    """One AVL SURFACE with a section at every spanwise node of coefpack's cosine lattice
    (one strip between two), chord and twist from :func:`coefpack.panel.geometry.stations`:
    AVL interpolates ``chord sin(Ainc)`` and ``chord cos(Ainc)`` linearly between its sections
    (a ruled surface), which with a foot and a head section only would put 2.5 deg of a
    10 deg twist half-way up instead of 5."""
    from coefpack.panel.geometry import cosine_spacing, stations

    le, chord_vec, _, _ = stations(surface, cosine_spacing(n_span))
    chord = np.linalg.norm(chord_vec, axis=1)
    twist = -np.degrees(np.arctan2(chord_vec[:, 1], -chord_vec[:, 0]))
    naca = [f"NACA\n{int(round(100 * camber))}500"] if camber > 0 else []
    rows = [f"SURFACE\n{surface.name}\n{n_chord} 1.0"]
    for p, c, t in zip(le, chord, twist):
        rows += [f"SECTION\n{-p[0]:.12g} {p[2]:.12g} {p[1]:.12g} {c:.12g} {t:.12g} 1 0.0", *naca]
    return "\n".join(rows)


def avl_geometry(case: dict, n_chord: int, n_span: int) -> str:
    """The AVL input file of ``case`` on ``n_chord x n_span`` vortices per surface."""
    sections = sail_sections(case)
    area = sum(0.5 * np.sum((s.chord_m[1:] + s.chord_m[:-1]) * np.diff(s.le_m[:, 2])) for s in sections.surfaces)
    surfaces = [_surface(s, case["camber"], n_chord, n_span) for s in sections.surfaces]
    return "\n".join([case["name"], "0.0", "1 0 0.0", f"{2.0 * area:.12g} 1.0 1.0", "0.0 0.0 0.0",
                      *surfaces]) + "\n"


def _value(text: str, key: str) -> float:
    m = re.search(rf"{re.escape(key)}\s*=\s*(-?[0-9.]+(?:E[-+]?\d+)?)", text)
    if m is None:
        raise RuntimeError(f"AVL output has no {key}: {text[:200]!r}")
    return float(m.group(1))


def _z_ce(strips: str) -> float:
    """Lift-weighted strip height (m) from AVL's FS table (``j Yle Chord Area c_cl ai cl_norm
    cl ...``): the strip lift is ``q cl Area``. (Its ``c cl`` column is ``c`` times the force
    *normal* to the strip, ``aero.f``: ``CNC = CNC + CR*(ENSY*DCFY + ENSZ*DCFZ)``, which tilts
    with the twist.)"""
    num = den = 0.0
    for line in strips.splitlines():
        f = line.split()
        if len(f) >= 13 and f[0].isdigit():
            y, area, cl = float(f[1]), float(f[3]), float(f[7])
            num += y * cl * area
            den += cl * area
    return num / den


def run_avl(exe: str, geometry: str, command: str) -> dict:
    """Run AVL on ``geometry`` with the OPER ``command`` (``A A 15`` or ``A C 1``)."""
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "g.avl").write_text(geometry, encoding="utf-8")
        keys = f"LOAD g.avl\nOPER\n{command}\nX\nFT ft.txt\nFS fs.txt\n\nQUIT\n"
        subprocess.run([exe], input=keys, text=True, cwd=tmp, capture_output=True, check=True, timeout=120)
        total = (Path(tmp) / "ft.txt").read_text(encoding="utf-8")
        strips = (Path(tmp) / "fs.txt").read_text(encoding="utf-8")
    return {"alpha_deg": _value(total, "Alpha"), "cl": _value(total, "CLtot"), "cdi": _value(total, "CDff"),
            "z_ce_m": _z_ce(strips)}


def reference(exe: str) -> dict:
    cases = []
    for case in CASES:
        runs = []
        for nc, ns in LEVELS:
            geometry = avl_geometry(case, nc, ns)
            fixed = run_avl(exe, geometry, f"A A {alpha_deg(case):.12g}")
            trimmed = run_avl(exe, geometry, f"A C {CL_TARGET:.12g}")
            runs.append({"n_chord": nc, "n_span": ns, "at_alpha": {k: fixed[k] for k in ("cl", "cdi", "z_ce_m")},
                         "trimmed": {k: trimmed[k] for k in ("alpha_deg", "cdi", "z_ce_m")}})
        ext = {g: {k: richardson([r[g][k] for r in runs]) for k in runs[0][g]} for g in ("at_alpha", "trimmed")}
        cases.append({**case, "alpha_deg": alpha_deg(case), "runs": runs, "extrapolated": ext})
        print(case["name"], {k: round(v["value"], 5) for k, v in ext["at_alpha"].items()},
              {k: round(v["value"], 5) for k, v in ext["trimmed"].items()}, flush=True)
    return {"source": "AVL 3.32 (flat chord-line lattice along x, incidence and camber in the normals, legs "
                      "along x, IYsym image plane); Richardson-extrapolated over the lattices of each case "
                      "(bench/avl_sail_reference.py)",
            "avl_version": "3.32", "axes": "avl (x, y, z) = coefpack (-x, z, y)", "alpha_mid_deg": ALPHA_MID_DEG,
            "cl_target": CL_TARGET, "sail": SAIL, "jib": JIB,
            "reference_area": "planform area of the real sails (trapezoids), the image excluded", "cases": cases}


def main() -> None:
    exe = os.environ.get("AVL_EXE", "avl")
    data = reference(exe)
    OUT.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    print(f"wrote {OUT.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
