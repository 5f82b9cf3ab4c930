"""The reproducibility policy (docs/reproducibility.md): what "the same pack" means, and how it is checked.

* On one machine a rebuild is **byte-identical** (fixed seeds, one BLAS
  thread, canonical JSON, deterministic Parquet).
* Across machines it is **numerically equivalent**: every number of every
  JSON document and every Parquet table agrees within
  ``|a - b| <= atol + rtol * max(|a|, |b|)``, with :data:`RTOL` and
  :data:`ATOL`; everything else (keys, lengths, strings, booleans, column
  names and types) is equal. OpenBLAS picks other kernels on other CPU
  families (SkylakeX, Haswell, ...), which changes the last bits of sums.

:func:`compare_packs` is the one comparison: the committed-release test,
``coefpack diff`` and the release changelog all use it (or
:func:`compare_values` on single documents).
"""

from __future__ import annotations

import importlib
import math
import platform
import re
from dataclasses import dataclass, field

# Measured (docs/reproducibility.md): the demo rebuilt with OpenBLAS's Haswell and Sandybridge kernels
# against its release made with SkylakeX ones moves model numbers by up to 1.5e-8 relative (the foil fits
# are iterative and stop on tolerances of 1e-10..1e-12, so the kernels shift where they stop). RTOL
# leaves a factor 100 for other CPUs and is still 2,600 times below the smallest relative standard
# error of any demo coefficient (2.6e-3, foil/rudder dAS_dpitch).
RTOL = 1e-6
# For values that are zero up to rounding (an RBF weight of 1e-17, an interpolation error of 3e-11 N):
# 1e-9 in SI units is 800 times below the smallest standard error of any demo coefficient (8.1e-7 m^2).
ATOL = 1e-9
# QA documents hold diagnostics drawn for people (residuals, studentized residuals, t statistics of mean
# residuals per input level) that are differences of nearly equal numbers: measured up to 3e-7 across
# kernels. 1e-6 is invisible in every figure and a millionth of a t statistic's unit standard error.
QA_ATOL = 1e-6
# Work counters of iterative solvers say how a fit got there, not what it is (4 or 5 evaluations on
# other kernels): not compared.
COUNTERS = frozenset({"evaluations", "iterations"})


@dataclass(frozen=True)
class Tolerance:
    """``|a - b| <= atol + rtol * max(|a|, |b|)`` is numerical noise."""

    rtol: float = RTOL
    atol: float = ATOL

    def __post_init__(self):
        for name in ("rtol", "atol"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, not {value}")

    def close(self, a: float, b: float) -> bool:
        if math.isnan(a) or math.isnan(b):
            return math.isnan(a) and math.isnan(b)
        return a == b or abs(a - b) <= self.atol + self.rtol * max(abs(a), abs(b))


POLICY = Tolerance()


def relative_change(a: float, b: float) -> float:
    """``|a - b| / max(|a|, |b|)`` (0 for equal values)."""
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(a), abs(b))


@dataclass
class Comparison:
    """What :func:`compare_values` or :func:`compare_packs` found.

    ``differences`` are ``(where, a, b)`` beyond the tolerance (``where`` a file and a JSON path);
    ``largest_relative`` the largest relative change of any number within it (the noise), over
    numbers above ``atol`` (below it a value is zero up to rounding).
    """

    differences: list = field(default_factory=list)
    largest_relative: float = 0.0
    numbers: int = 0

    @property
    def same(self) -> bool:
        return not self.differences

    def merge(self, other: "Comparison") -> None:
        self.differences += other.differences
        self.largest_relative = max(self.largest_relative, other.largest_relative)
        self.numbers += other.numbers

    def verdict(self) -> str:
        if not self.same:
            return f"changed ({len(self.differences)} values beyond the tolerance)"
        if self.largest_relative == 0:
            return "same (identical values)"
        return f"same within numerical noise (largest relative change {self.largest_relative:.1g})"


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def compare_values(a, b, *, tolerance: Tolerance = POLICY, where: str = "") -> Comparison:
    """Walk two JSON values (dicts, lists, numbers, strings ...) and compare numbers within ``tolerance``."""
    out = Comparison()
    stack = [(where, a, b)]
    while stack:  # iterative: deep documents do not recurse
        path, x, y = stack.pop()
        if _is_number(x) and _is_number(y):
            out.numbers += 1
            if tolerance.close(float(x), float(y)):
                # values at or below atol are zero up to rounding: their relative change says nothing
                if not (math.isnan(x) or math.isnan(y)) and max(abs(x), abs(y)) > tolerance.atol:
                    out.largest_relative = max(out.largest_relative, relative_change(float(x), float(y)))
            else:
                out.differences.append((path, x, y))
        elif isinstance(x, dict) and isinstance(y, dict):
            for k in sorted(set(x) | set(y)):
                if k in COUNTERS:
                    continue
                if k not in x or k not in y:
                    out.differences.append((f"{path}/{k}", x.get(k), y.get(k)))
                else:
                    stack.append((f"{path}/{k}", x[k], y[k]))
        elif isinstance(x, list) and isinstance(y, list):
            if len(x) != len(y):
                out.differences.append((f"{path} (length)", len(x), len(y)))
            else:
                stack.extend((f"{path}/{i}", u, v) for i, (u, v) in enumerate(zip(x, y)))
        elif isinstance(x, str) and isinstance(y, str) and x != y:
            _compare_text(path, x, y, tolerance, out)
        elif x != y or type(x) is not type(y):
            out.differences.append((path, x, y))
    return out


_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def _compare_text(path: str, x: str, y: str, tolerance: Tolerance, out: Comparison) -> None:
    """Texts that print numbers (a stage's reason for a choice) are equal when their words are equal
    and the numbers agree within ``tolerance`` (a printed noise-level RMSE may read 9.1e-19 or 9.64e-19)."""
    nx, ny = _NUMBER.findall(x), _NUMBER.findall(y)
    if _NUMBER.split(x) != _NUMBER.split(y) or len(nx) != len(ny):
        out.differences.append((path, x, y))
        return
    for u, v in zip(map(float, nx), map(float, ny)):
        if not tolerance.close(u, v):
            out.differences.append((path, x, y))
            return


def _table_values(data: bytes) -> dict:
    from .pack.tables import read_parquet

    table = read_parquet(data)
    return {"columns": [f"{n}: {t}" for n, t in zip(table.column_names, table.schema.types)],
            "values": {n: table.column(n).to_pylist() for n in table.column_names}}


# What a rebuild may change without being a different pack: the code's own hash (any edit of a comment
# changes it), the platform it ran on, and the release bookkeeping.
IGNORED = {"pack.json": ("/provenance/code_sha256", "/provenance/platform", "/pack_version")}
BOOKKEEPING = ("manifest.json", "CHANGELOG.md")


def compare_packs(files_a: dict, files_b: dict, *, tolerance: Tolerance = POLICY, qa_atol: float = QA_ATOL,
                  ignored=IGNORED) -> Comparison:
    """Compare two packs' files by value: JSON documents walked, Parquet tables column by column.

    ``files_*`` map paths inside the pack to bytes (``Pack.files``). QA documents (``qa/``) are
    compared with ``atol`` at least ``qa_atol``. The manifest and a release's changelog are
    bookkeeping (they hold hashes of the bytes) and are not compared; ``ignored`` maps a file to
    JSON paths left out.
    """
    import json

    qa_tolerance = Tolerance(rtol=tolerance.rtol, atol=max(tolerance.atol, qa_atol))
    out = Comparison()
    names = (set(files_a) | set(files_b)) - set(BOOKKEEPING)
    for name in sorted(names):
        if name not in files_a or name not in files_b:
            out.differences.append((name, name in files_a, name in files_b))
            continue
        if name.endswith(".json"):
            a, b = json.loads(files_a[name]), json.loads(files_b[name])
            for path in ignored.get(name, ()):
                _drop(a, path), _drop(b, path)
        elif name.endswith(".parquet"):
            a, b = _table_values(files_a[name]), _table_values(files_b[name])
        else:
            a, b = files_a[name], files_b[name]
        out.merge(compare_values(a, b, tolerance=qa_tolerance if name.startswith("qa/") else tolerance, where=name))
    return out


def _drop(doc, path: str) -> None:
    *parents, last = path.strip("/").split("/")
    for p in parents:
        doc = doc.get(p, {}) if isinstance(doc, dict) else {}
    if isinstance(doc, dict):
        doc.pop(last, None)


def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what ``platform`` knows."""
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            cpu = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return cpu


#: The libraries whose BLAS computes a pack's numbers (numpy's, SciPy's, and the SCS solver's under cvxpy).
#: :func:`platform_id` loads them before it lists the BLAS libraries, so that the list does not depend on
#: which stages ran in the process: a build whose stages all come from the cache loads none of them, and
#: its pack.json listed numpy's library alone where a fresh build of the same inputs listed all three.
BLAS_USERS = ("numpy", "scipy.linalg", "scs")


def platform_id() -> dict:
    """What makes the last bits of a fit: machine, CPU model and the BLAS kernels threadpoolctl reports
    for the libraries of :data:`BLAS_USERS` (those installed)."""
    from threadpoolctl import threadpool_info

    for name in BLAS_USERS:
        try:
            importlib.import_module(name)
        except ImportError:   # not installed: its BLAS computes nothing here
            pass
    cpu = cpu_model()
    blas = sorted({f"{i.get('internal_api')} {i.get('version')} {i.get('architecture')}"
                   for i in threadpool_info() if i.get("user_api") == "blas"})
    return {"machine": platform.machine(), "system": platform.system(), "cpu": cpu, "blas": blas}
