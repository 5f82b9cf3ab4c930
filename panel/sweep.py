"""Panel sweeps over trim controls: our lattice over a grid, written as a ``[[sweep]]`` file.

Seed 001 (sec. 6) ran thousands of panel-code cases over trim controls and fitted
response surfaces to them; ``coefpack sweep`` does the same with coefpack's lattice:

    coefpack sweep raw_data/nacra17-demo/geometry/sailplan.csv \\
        --grid awa_deg=20:40:7 twist_deg=0:20:5 --out bem/lattice.csv [--scheduler tcp://host:8786]

Every value of the geometry controls (``twist_deg``) is one *geometry*: one lattice,
one LU factorization, and a back-substitution per onset (``awa_deg``) on it. The
trailing legs are therefore fixed per geometry: along the body axis
(``wake="body"``), or frozen along the onset at the middle of the ``awa_deg`` grid
(``wake="onset"``, stated in the file's header). Geometries run through a
``concurrent.futures`` executor: a local process pool, or a Dask cluster's
(``distributed.Client(address).get_executor()``). Rows are written in grid order
as geometries complete, so the file is byte-identical whatever the executor, and a
run interrupted mid-way resumes from the geometries already written.

The file follows the raw-data contract's sweep format (docs/raw-data.md,
``bem/*.csv``): ``case_id``, the inputs ``awa_deg, twist_deg`` and the outputs
``cl, cdi, z_ce_m`` and ``cfx, cfy, cfz`` (boat axes, on ``q A_ref``), ``cmx, cmy,
cmz`` (about the origin, on ``q A_ref L_ref`` with ``L_ref`` = 1 m).
"""

from __future__ import annotations

import json
import os
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from coefpack.errors import DataError

INPUTS = ("awa_deg", "twist_deg")
OUTPUTS = ("cl", "cdi", "z_ce_m", "cfx", "cfy", "cfz", "cmx", "cmy", "cmz")
HEADER_TAG = "# coefpack sweep "


@dataclass(frozen=True)
class SweepSpec:
    """Everything that determines a sweep's numbers (recorded in the file's header)."""

    sections_file: str
    sections_sha256: str
    awa_deg: tuple
    twist_deg: tuple
    mirror_z_m: float | None
    n_chord: int = 10
    n_span: int = 40
    wake: str = "onset"
    forces: str = "all"
    lattice: str = "ring"

    @property
    def wake_awa_deg(self) -> float:
        """Onset angle (deg) the legs follow with ``wake="onset"``: the middle of the grid."""
        return 0.5 * (min(self.awa_deg) + max(self.awa_deg))

    def header(self) -> str:
        fields = asdict(self)
        if fields["lattice"] == "ring":
            del fields["lattice"]        # the header of files written before the option, so they resume
        return HEADER_TAG + json.dumps(fields, sort_keys=True)

    @property
    def n_cases(self) -> int:
        return len(self.awa_deg) * len(self.twist_deg)


def parse_grid(text: str):
    """``NAME=lo:hi:n`` (``n`` values, ends included) or ``NAME=v1,v2,...`` -> ``(NAME, values)``.

    Raises ValueError with a one-line reason (the CLI turns it into a usage error).
    """
    name, sep, spec = text.partition("=")
    if not sep or name not in INPUTS:
        raise ValueError(f"expected NAME=lo:hi:n or NAME=v1,v2 with NAME one of {', '.join(INPUTS)}, not {text!r}")
    try:
        if ":" in spec:
            lo, hi, n = spec.split(":")
            if int(n) < 1 or (int(n) == 1 and float(lo) != float(hi)):
                raise ValueError
            values = np.linspace(float(lo), float(hi), int(n))
        else:
            values = np.array([float(v) for v in spec.split(",")])
    except ValueError:
        raise ValueError(f"{name}: expected lo:hi:n (n >= 1) or a comma-separated list, not {spec!r}") from None
    if not np.all(np.isfinite(values)) or len(np.unique(values)) != len(values):
        raise ValueError(f"{name}: values must be finite and distinct, not {spec!r}")
    return name, tuple(float(v) for v in values)


def solve_geometry(sections, spec: SweepSpec, twist_deg: float) -> list:
    """Rows (dicts) of one geometry: the sail plan twisted by ``twist_deg``, one factorization,
    every onset of ``spec.awa_deg`` by back-substitution. One BLAS thread, so the sums do
    not depend on where it runs."""
    from threadpoolctl import threadpool_limits

    from . import forces, geometry
    from .solver import IllPosedWakeError, OnsetFlow, Solver

    with threadpool_limits(limits=1, user_api="blas"):
        lattice = geometry.build_lattice(geometry.twisted(sections, twist_deg), spec.n_chord, spec.n_span,
                                         kind=spec.lattice)
        solver = Solver(lattice, OnsetFlow(awa_deg=spec.wake_awa_deg), spec.mirror_z_m,
                        wake=spec.wake, forces=spec.forces)
        area = reference_area_m2(sections, spec)
        mid = 0.5 * (lattice.seg_a_m + lattice.seg_b_m)
        from_ahead = forces.onset_from_ahead(lattice, OnsetFlow(awa_deg=0.0))
        rows = []
        for awa in spec.awa_deg:
            if not from_ahead(awa):
                raise IllPosedWakeError(lattice.path, f"awa {awa:g} deg (twist {twist_deg:g} deg) meets a sail "
                                        "more than 90 deg off its chord, from abaft its trailing edge: the flow "
                                        "separates there and a prescribed-wake lattice does not apply")
            flow = OnsetFlow(awa_deg=awa)
            r = forces.evaluate(solver, flow, reference_area_m2=area)
            f_seg = forces.segment_forces(solver, r.gamma, flow)
            q = 0.5 * flow.rho_kgm3 * r.aws_mps ** 2
            cf = r.force_n / (q * area)
            cm = np.cross(mid, f_seg).sum(axis=0) / (q * area * 1.0)
            rows.append({"awa_deg": awa, "twist_deg": twist_deg, "cl": r.cl, "cdi": r.cdi, "z_ce_m": r.z_ce_m,
                         **dict(zip(("cfx", "cfy", "cfz"), cf)), **dict(zip(("cmx", "cmy", "cmz"), cm))})
    return rows


def _lines(rows, first_case: int) -> str:
    out = []
    for k, row in enumerate(rows):
        values = ",".join(repr(float(row[c])) for c in INPUTS + OUTPUTS)
        out.append(f"sw-{first_case + k + 1:05d},{values}\n")
    return "".join(out)


def _preamble(spec: SweepSpec, area_note: str) -> str:
    wake = ("legs along the body axis (aft)" if spec.wake == "body"
            else f"legs frozen along the onset at awa = {spec.wake_awa_deg:g} deg per geometry")
    return (f"{spec.header()}\n# coefpack.panel vortex lattice, {spec.n_chord} x {spec.n_span} panels per surface, "
            f"{wake}, forces booked on {spec.forces} bound filaments, {spec.lattice} lattice; boat axes; cf on q A_ref, cm about "
            f"the origin on q A_ref L_ref with {area_note}, L_ref = 1 m\n"
            f"case_id,{','.join(INPUTS + OUTPUTS)}\n")


def _done_geometries(out: Path, spec: SweepSpec) -> tuple[int, str | None]:
    """``(geometries complete in out, text to keep)``; text None when ``out`` needs no rewrite.

    A file that is not this sweep's (another header) is refused, never overwritten.
    """
    if not out.exists():
        return 0, None
    text = out.read_text(encoding="utf-8")
    if not text.startswith(spec.header() + "\n"):
        raise DataError(str(out), "exists and is not a partial run of this sweep (its header differs): "
                        "choose another --out, or remove it yourself", line=1)
    keep, rows = [], 0
    for line in text.splitlines(keepends=True):
        if not line.endswith("\n"):
            break                                # a row cut off by an interruption
        keep.append(line)
        rows += 0 if line.startswith(("#", "case_id")) else 1
    per = len(spec.awa_deg)
    done = rows // per
    body = [ln for ln in keep if not ln.startswith(("#", "case_id"))][: done * per]
    head = [ln for ln in keep if ln.startswith(("#", "case_id"))]
    kept = "".join(head + body)
    return done, (None if kept == text else kept)


def _append(out: Path, text: str) -> None:
    with open(out, "a", encoding="utf-8") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())


def _replace(out: Path, text: str) -> None:
    tmp = out.with_name(f".{out.name}.resume")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, out)


def run_sweep(spec: SweepSpec, out, *, executor: Executor | None = None, workers: int | None = None,
              progress: bool = False) -> dict:
    """Run the sweep into ``out`` (resuming it), geometries in parallel on ``executor``
    (default: a local process pool of ``workers``). Returns ``{"cases", "resumed", "computed"}``."""
    from . import mesh

    out = Path(out)
    sections = mesh.read_sections(spec.sections_file)
    done, kept = _done_geometries(out, spec)
    if kept is not None:
        _replace(out, kept)
    pending = list(range(done, len(spec.twist_deg)))
    per = len(spec.awa_deg)
    if not pending:
        return {"cases": spec.n_cases, "resumed": spec.n_cases, "computed": 0}
    own = executor is None
    pool = ProcessPoolExecutor(max_workers=workers) if own else executor
    bar = _progress_bar(spec.n_cases, done * per, progress)
    try:
        futures = {pool.submit(solve_geometry, sections, spec, spec.twist_deg[g]): g for g in pending}
        ready, next_g = {}, pending[0]
        for fut in as_completed(futures):
            ready[futures[fut]] = fut.result()
            while next_g in ready:                     # write in grid order: same bytes on any executor
                text = _lines(ready.pop(next_g), next_g * per)
                if next_g == 0:
                    text = _preamble(spec, f"A_ref = {reference_area_m2(sections, spec):.6g} m2") + text
                _append(out, text)
                bar.update(per)
                next_g += 1
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise
    finally:
        bar.close()
        if own:
            pool.shutdown(cancel_futures=True)
    return {"cases": spec.n_cases, "resumed": done * per, "computed": len(pending) * per}


def reference_area_m2(sections, spec: SweepSpec) -> float:
    """``A_ref`` (m^2) of every row: the planform area of the untwisted lattice (a twist
    skews the panels a little, and one area must hold for the whole file)."""
    from .geometry import build_lattice

    return float(build_lattice(sections, spec.n_chord, spec.n_span).surface_area_m2().sum())


def _progress_bar(total: int, initial: int, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, unit="case", disable=not enabled, desc="sweep")
