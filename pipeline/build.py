"""The build: ingest, run every stage the campaign has data for, write the pack.

:class:`Build` is the one orchestrating object (in the spirit of pvlib's
``ModelChain``); every stage it calls is a pure function in
``pipeline/stages/``. Stages whose input section is absent from
``campaign.toml`` are skipped and the pack says so.
"""

from __future__ import annotations

import importlib
import logging
import platform
import sys
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path

from .cache import StageCache, code_sha256, stage_key
from .errors import CoefpackError
from .ingest import ingest
from .records import Campaign
from .reproducibility import platform_id
from .stages import STAGE_NAMES, STAGES, Stage, Task
from .taskpool import TaskPool, default_workers, limited, usable
from .uptodate import open_digests, package_versions, save_record

log = logging.getLogger("coefpack.build")

#: Fitting libraries a stage's tasks import when they run (lazily, so that a
#: build without the stage never loads them). Before the first of those tasks
#: is forked the build imports them itself: forked workers inherit them, where
#: otherwise each worker would import cvxpy (1 s of CPU) and scipy.stats (0.5 s) again.
WORKER_IMPORTS = {"aero": ("cvxpy",), "foils": ("cvxpy", "scipy.stats", "scipy.optimize"), "hull": ("cvxpy",),
                  "sweeps": ("coefpack.pipeline.stages.sweeps", "sklearn.linear_model", "sklearn.preprocessing")}

@dataclass
class BuildResult:
    files: dict
    campaign: Campaign
    outputs: dict = field(default_factory=dict)   # stage label -> StageOutput
    missing: list = field(default_factory=list)
    seconds: dict = field(default_factory=dict)   # stage label -> wall time
    cache_hits: list = field(default_factory=list)
    gates: list = field(default_factory=list)     # QA gate verdicts (pipeline/qa.py)


class Build:
    """Build one campaign into pack files.

    Parameters
    ----------
    campaign_dir : path
        ``raw_data/<campaign>/``.
    cache_dir : path or None
        Stage cache folder; ``None`` runs every stage.
    progress : bool
        Show a progress bar over the stages.
    stages : collection of str, optional
        Run only these of ``stages.STAGE_NAMES``; the others are recorded as missing.
    workers : int, optional
        Processes that compute stage tasks side by side (``taskpool``); 1
        computes them one after the other in this process. Default: the
        cores this process may use. The pack's bytes do not depend on it.
    """

    def __init__(self, campaign_dir, cache_dir=None, progress: bool = False, stages=None,
                 workers: int | None = None):
        self.workers = default_workers() if workers is None else usable(workers)
        self.campaign_dir = Path(campaign_dir)
        self.cache = StageCache(cache_dir)
        self.progress = progress
        unknown = set(stages or ()) - set(STAGE_NAMES)
        if unknown:
            raise ValueError(f"unknown stages {sorted(unknown)}; known: {', '.join(STAGE_NAMES)}")
        self.stages = tuple(STAGE_NAMES if stages is None else stages)

    # -- stage runner ------------------------------------------------------------
    def _run(self, result: BuildResult, stage: Stage, task: Task, found: dict) -> dict:
        label = task.label
        key = stage_key(label, stage.module, task.inputs, task.settings)
        known = found.get(label)
        cached = known[1] if known is not None and known[0] == "hit" else \
            None if known is not None else self.cache.get(label.replace("/", "-"), key)
        if cached is not None:
            result.cache_hits.append(label)
            return cached
        if known is not None:  # computed by a worker of _prefetch
            doc, seconds = known[1], known[2]
        else:
            start = time.perf_counter()
            doc = task.compute()
            seconds = time.perf_counter() - start
        result.seconds[label] = round(seconds, 3)
        log.info("%s: %.2f s", label, result.seconds[label])
        self.cache.put(label.replace("/", "-"), key, doc)
        return doc

    def _runnable(self, result: BuildResult, stage: Stage) -> bool:
        """Whether ``stage`` runs; if not, record why in ``result.missing``."""
        reason = stage.absent(result.campaign)
        if reason is not None:
            result.missing.append({"stage": stage.family, "reason": reason})
        elif stage.name not in self.stages:
            result.missing.append({"stage": stage.name, "reason": "not selected for this build"})
        return reason is None and stage.name in self.stages

    def _prefetch(self, campaign: Campaign, runnable: list, missing: dict) -> dict:
        """Cache look-ups of every task, and the tasks to compute computed in up to ``workers`` processes.

        Returns ``{label: ("hit", doc) | ("computed", doc, seconds)}``.
        A stage's tasks start once the stages it needs are done, the latest
        stages of the table first (the sweeps, the costliest, need nothing
        and so start at once). A task that failed, and the stages waiting
        for it, are left to :meth:`run`'s serial loop, which raises the
        serial build's error.
        """
        from tqdm import tqdm

        found, plans, pending = {}, {}, list(runnable)
        names = {stage.name for stage in runnable}
        pool = TaskPool(self.workers)
        bar = tqdm(total=len(runnable), desc=campaign.config.name, unit="stage", disable=not self.progress,
                   leave=False)

        def done(name):
            return name not in names or (name in plans and all(k in found for k in plans[name]))

        def last(name):
            return found[plans[name][-1]][1] if plans.get(name) else None

        try:
            while True:
                starts = []  # (stage index, key, compute): plan until no more stage is ready
                while ready := [s for s in pending if all(done(n) for n in s.needs)]:
                    for stage in ready:
                        pending.remove(stage)
                        starts += self._plan(stage, campaign, {n: (last(n), missing.get(n)) for n in stage.needs},
                                             plans, found)
                # Tasks whose libraries are loaded first, so that the workers start while the build
                # imports the others; then the latest stages first. Stable: the tasks' order kept.
                for index, key, compute in sorted(starts, key=lambda s: (_unloaded(STAGES[s[0]].name), -s[0])):
                    for module in WORKER_IMPORTS.get(STAGES[index].name, ()):
                        importlib.import_module(module)
                    pool.submit(key, compute)
                # While the workers compute: the code hashes of the stage keys and the provenance
                # (every module reachable from here parsed once; 0.5-1 s without a cache folder).
                code_sha256("coefpack.pipeline.build")
                if not pool.busy:
                    return found
                for key, doc, seconds in pool.collect():
                    if doc is not None:
                        found[key[0]] = ("computed", doc, seconds)
                        bar.set_postfix_str(key[0])
                bar.update(sum(done(s.name) for s in runnable if s.name in plans) - bar.n)
        finally:
            pool.close()
            bar.close()

    def _plan(self, stage: Stage, campaign: Campaign, upstream: dict, plans: dict, found: dict) -> list:
        """The labels of ``stage``'s tasks into ``plans``, cache hits into ``found``; the tasks to compute."""
        try:
            tasks = stage.tasks(campaign, upstream)
        except Exception:  # raised again, in order, by the serial loop
            return []
        plans[stage.name], starts = [], []
        for task in tasks:
            plans[stage.name].append(task.label)
            if self.cache.folder is not None:  # without a cache the key is hashed later, in _run
                key = stage_key(task.label, stage.module, task.inputs, task.settings)
                cached = self.cache.get(task.label.replace("/", "-"), key)
                if cached is not None:
                    found[task.label] = ("hit", cached)
                    continue
            starts.append((STAGES.index(stage), (task.label,), task.compute))
        return starts

    def run(self) -> BuildResult:
        """Ingest, run every stage of :data:`~coefpack.pipeline.stages.STAGES` in order, assemble the pack."""
        from .qa import apply_gates

        digests = open_digests(self.cache.folder)  # code hashes skip unchanged source files
        result = BuildResult(files={}, campaign=ingest(self.campaign_dir))
        runnable = [stage for stage in STAGES if self._runnable(result, stage)]
        missing = {m["stage"]: m["reason"] for m in result.missing}
        with limited(self.workers), small_pages():
            found = self._prefetch(result.campaign, runnable, missing) if self.workers > 1 else {}
            self._serial(result, runnable, missing, found, progress=self.progress and self.workers == 1)
        result.gates = apply_gates(result.campaign.config, result.outputs)
        result.files = self.assemble(result)
        digests.save()
        return result

    def _serial(self, result: BuildResult, runnable: list, missing: dict, found: dict, progress: bool) -> None:
        """Every task in the table's order: from ``found`` (the cache, the workers) or computed here."""
        from tqdm import tqdm

        docs: dict[str, dict] = {}  # stage name -> document of its last task, for the stages that need it
        with tqdm(total=len(runnable), desc=result.campaign.config.name, unit="stage",
                  disable=not progress, leave=False) as bar:
            for stage in runnable:
                upstream = {n: (docs.get(n), missing.get(n)) for n in stage.needs}
                for task in stage.tasks(result.campaign, upstream):
                    bar.set_postfix_str(task.label)
                    docs[stage.name] = self._run(result, stage, task, found)
                    result.outputs[task.label] = stage.output(docs[stage.name])
                bar.update()

    # -- pack assembly ---------------------------------------------------------------
    def assemble(self, result: BuildResult) -> dict:
        """Every file of the pack; the pack writer owns the layout, the build adds the provenance."""
        from .pack.writer import pack_files

        campaign = result.campaign
        provenance = {
            "raw_files": campaign.raw_sha256,
            "code_version": _code_version(),
            "code_sha256": code_sha256("coefpack.pipeline.build"),
            "packages": package_versions(),
            "python": ".".join(platform.python_version_tuple()[:2]),
            "platform": platform_id(),  # where the bytes come from (docs/reproducibility.md)
            "settings": {"seed": 0, "campaign": _settings(campaign.config)},
        }
        return pack_files(campaign=campaign, outputs=result.outputs, missing=result.missing, gates=result.gates,
                          provenance=provenance)


@contextmanager
def small_pages():
    """Within: numpy asks for no transparent huge pages (``madvise(MADV_HUGEPAGE)``) for its arrays.

    Where the kernel compacts memory to fault a huge page in (THP ``defrag``
    set to ``madvise``, this machine's default), every fresh n^2 matrix of the
    sweeps' factorizations paid for it: the demo's sweep took 2.5 s of system
    time with the advice and 0.4 s without (user time the same, the numbers
    the same bits: only how pages are mapped changes). numpy's switch is
    private (``_set_madvise_hugepage``, numpy >= 1.20): without it nothing
    changes.
    """
    try:
        from numpy._core import multiarray
    except ImportError:  # numpy 1.x names it numpy.core
        from numpy.core import multiarray
    setter = getattr(multiarray, "_set_madvise_hugepage", None)
    if setter is None:
        yield
        return
    before = setter(False)
    try:
        yield
    finally:
        setter(before)


#: glibc ``mallopt`` parameters of :func:`keep_freed_memory` (``malloc.h``) and their values:
#: blocks up to 32 MiB (glibc's own ceiling for its dynamic threshold) from the heap, and up to
#: 256 MiB of freed heap kept for the next allocations.
MALLOPT = {-3: 32 << 20, -1: 256 << 20}  # M_MMAP_THRESHOLD, M_TRIM_THRESHOLD


def keep_freed_memory() -> bool:
    """For the rest of this process (and the workers it forks): freed memory is kept for reuse.

    glibc returns a freed block of more than 128 KiB to the kernel at once (or trims the heap
    under it) and faults it in again at the next allocation. The GP fits of the DSYHS series
    allocate and free a few-MB kernel gradient some 2,500 times: 1.4 million page faults and
    5-6 s of system time in a 17-19 s build, 0.7 s with the memory kept (peak RSS 246 MB
    against 244; docs/benchmarks.md). Numbers are not affected: only where blocks come from.
    The command line's ``build`` calls it; a library caller keeps its process's settings.
    Returns whether it applied (glibc only; elsewhere nothing changes).
    """
    import ctypes

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    return mallopt is not None and all(mallopt(param, value) == 1 for param, value in MALLOPT.items())


def _unloaded(stage: str) -> bool:
    """Whether a library of :data:`WORKER_IMPORTS` of ``stage`` is not imported yet."""
    return any(module not in sys.modules for module in WORKER_IMPORTS.get(stage, ()))


def _code_version() -> str:
    import coefpack

    return coefpack.__version__


def _settings(cfg) -> dict:
    doc = asdict(cfg)
    doc.pop("boat", None)
    return doc


def build_campaign(campaign_dir, out_dir=None, cache_dir=None, progress=False, stages=None,
                   workers=None) -> tuple[Path, BuildResult]:
    """Build ``campaign_dir`` and install the pack atomically at ``out_dir``.

    Returns the pack folder and the build result. On any error nothing is
    written to ``out_dir``.
    """
    from .campaign import load_campaign_config
    from .outputs import check_cache_dir, check_target
    from .pack.verify import verify_folder
    from .pack.writer import write_atomic

    # The target is checked before hours of fitting, and again just before the write.
    default = out_dir is None
    out = Path("fits") / load_campaign_config(Path(campaign_dir)).name if default else Path(out_dir)
    check_target(out, "pack", make_parents=default)
    if cache_dir is not None:
        check_cache_dir(cache_dir)
    result = Build(campaign_dir, cache_dir=cache_dir, progress=progress, stages=stages, workers=workers).run()
    failed = [g for g in result.gates if g["status"] == "failed" and g["on_fail"] == "error"]
    if failed:
        raise CoefpackError("QA gate failed: " + "; ".join(g["message"] for g in failed))
    check_target(out, "pack", make_parents=default)
    write_atomic(result.files, out, verify=verify_folder)
    save_record(campaign_dir=campaign_dir, cache_dir=cache_dir, out=out,
                stages=STAGE_NAMES if stages is None else stages, result=result)
    return out, result
