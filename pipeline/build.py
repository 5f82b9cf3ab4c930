"""The build: ingest, run every stage the campaign has data for, write the pack.

:class:`Build` is the one orchestrating object (in the spirit of pvlib's
``ModelChain``); every stage it calls is a pure function in
``pipeline/stages/``. Stages whose input section is absent from
``campaign.toml`` are skipped and the pack says so.
"""

from __future__ import annotations

import logging
import platform
import time
from dataclasses import asdict, dataclass, field
from importlib.metadata import PackageNotFoundError, version
from importlib.util import find_spec
from pathlib import Path

from .cache import StageCache, code_sha256, stage_key
from .errors import CoefpackError
from .ingest import ingest
from .pack.format import FORMAT_VERSION, UNRELEASED_VERSION, model_file, qa_file
from .records import Campaign, StageOutput, TwistRates
from .reproducibility import platform_id
from .units import UNITS, split_unit

log = logging.getLogger("coefpack.build")

STAGES = ("twist", "aero", "foils", "hull", "sweeps")  # in run order: twist feeds aero

PACKAGES = ("numpy", "scipy", "pandas", "pyarrow", "scikit-learn", "cvxpy", "trimesh", "jsonschema")
UNIT_NAMES = {"deg": "deg", "rad": "rad", "mps": "m/s", "kts": "kn", "m": "m", "mm": "mm", "m2": "m^2",
              "m3": "m^3", "n": "N", "nm": "N m", "kgm3": "kg/m^3"}


def package_versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def _output_to_json(out: StageOutput) -> dict:
    return {"models": out.models, "qa": out.qa, "notes": list(out.notes)}


def _output_from_json(doc: dict) -> StageOutput:
    return StageOutput(models=doc["models"], qa=doc["qa"], notes=tuple(doc["notes"]))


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
        Run only these of ``STAGES``; the others are recorded as missing.
    """

    def __init__(self, campaign_dir, cache_dir=None, progress: bool = False, stages=None):
        self.campaign_dir = Path(campaign_dir)
        self.cache = StageCache(cache_dir)
        self.progress = progress
        unknown = set(stages or ()) - set(STAGES)
        if unknown:
            raise ValueError(f"unknown stages {sorted(unknown)}; known: {', '.join(STAGES)}")
        self.stages = tuple(STAGES if stages is None else stages)

    # -- stage runner ------------------------------------------------------------
    def _run(self, result: BuildResult, label: str, module: str, inputs: dict, settings: dict, fn):
        key = stage_key(label, module, inputs, settings)
        cached = self.cache.get(label.replace("/", "-"), key)
        if cached is not None:
            result.cache_hits.append(label)
            return cached
        start = time.perf_counter()
        doc = fn()
        result.seconds[label] = round(time.perf_counter() - start, 3)
        log.info("%s: %.2f s", label, result.seconds[label])
        self.cache.put(label.replace("/", "-"), key, doc)
        return doc

    def run(self) -> BuildResult:
        campaign = ingest(self.campaign_dir)
        cfg = campaign.config
        raw = campaign.raw_sha256
        result = BuildResult(files={}, campaign=campaign)
        boat = asdict(cfg.boat)

        tasks = []  # (label, callable) in a fixed order: twist feeds aero

        def available(stage: str) -> bool:
            if stage not in self.stages:
                result.missing.append({"stage": stage, "reason": "not selected for this build"})
                return False
            if find_spec(f"coefpack.pipeline.stages.{stage}") is None:
                result.missing.append({"stage": stage, "reason": "this coefpack version has no such stage"})
                return False
            return True

        twist_holder: dict = {}
        if cfg.sailplan is None:
            result.missing.append({"stage": "twist", "reason": "no [sailplan] in campaign.toml"})
        elif not cfg.sailplan.sail_sets:
            result.missing.append({"stage": "twist", "reason": "no [[sailplan.sail_set]] in campaign.toml says "
                                                                "which sails of the sail plan make a sail set"})
        elif available("twist"):
            def twist_task():
                from .stages.twist import fit_sail_set_rates

                def compute():
                    rates, qa = fit_sail_set_rates(campaign.sailplan, cfg.boat, cfg.sailplan)
                    return {"rates": {k: asdict(v) for k, v in rates.items()}, "qa": qa}
                doc = self._run(result, "twist", "coefpack.pipeline.stages.twist",
                                {"sailplan": raw[cfg.sailplan.file]},
                                {"boat": boat, "sailplan": asdict(cfg.sailplan)}, compute)
                twist_holder["rates"] = {k: TwistRates(**v) for k, v in doc["rates"].items()}
                result.outputs["twist"] = StageOutput(qa={f"twist/{k}": v for k, v in doc["qa"].items()})
            tasks.append(("twist", twist_task))

        if cfg.windtunnel is None:
            result.missing.append({"stage": "aero", "reason": "no [windtunnel] in campaign.toml"})
        elif available("aero"):
            def aero_task():
                from .stages.aero import fit_aero

                rates = twist_holder.get("rates")
                # Without rates the aero model says why, in the words the pack uses for the missing stage.
                reason = None if rates else next(
                    (f"twist stage: {m['reason']}" for m in result.missing if m["stage"] == "twist"),
                    "twist stage did not run")
                doc = self._run(result, "aero", "coefpack.pipeline.stages.aero",
                                {"files": {f: raw[f] for f in cfg.windtunnel.files}},
                                {"boat": boat, "windtunnel": asdict(cfg.windtunnel),
                                 "twist": {k: asdict(v) for k, v in rates.items()} if rates else None,
                                 "twist_missing": reason},
                                lambda: _output_to_json(fit_aero(campaign.windtunnel, cfg.boat, cfg.windtunnel, rates,
                                                                 twist_missing_reason=reason)))
                result.outputs["aero"] = _output_from_json(doc)
            tasks.append(("aero", aero_task))

        if not cfg.foils:
            result.missing.append({"stage": "foil", "reason": "no [[foil]] in campaign.toml"})
        elif available("foils"):
            for foil in cfg.foils:
                def foil_task(foil=foil):
                    from .stages.foils import fit_foil

                    excluded = tuple(e for e in campaign.exclusions if e.path == foil.file)
                    doc = self._run(result, f"foil/{foil.name}", "coefpack.pipeline.stages.foils",
                                    {"file": raw[foil.file]}, {"boat": boat, "foil": asdict(foil)},
                                    lambda: _output_to_json(fit_foil(campaign.foils[foil.name], foil, cfg.boat, excluded)))
                    result.outputs[f"foil/{foil.name}"] = _output_from_json(doc)
                tasks.append((f"foil/{foil.name}", foil_task))

        if cfg.hull is None:
            result.missing.append({"stage": "hull", "reason": "no [hull] in campaign.toml"})
        elif available("hull"):
            def hull_task():
                from .stages.hull import fit_hull

                doc = self._run(result, "hull", "coefpack.pipeline.stages.hull", {"file": raw[cfg.hull.file]},
                                {"boat": boat, "hull": asdict(cfg.hull)},
                                lambda: _output_to_json(fit_hull(campaign.hull, cfg.hull, cfg.boat)))
                result.outputs["hull"] = _output_from_json(doc)
            tasks.append(("hull", hull_task))

        if not cfg.sweeps:
            result.missing.append({"stage": "surface", "reason": "no [[sweep]] in campaign.toml"})
        elif available("sweeps"):
            for sweep in cfg.sweeps:
                def sweep_task(sweep=sweep):
                    from .stages.sweeps import fit_sweep

                    doc = self._run(result, f"surface/{sweep.name}", "coefpack.pipeline.stages.sweeps",
                                    {"file": raw[sweep.file]}, {"sweep": asdict(sweep), "seed": 0},
                                    lambda: _output_to_json(fit_sweep(campaign.sweeps[sweep.name], sweep, seed=0)))
                    result.outputs[f"surface/{sweep.name}"] = _output_from_json(doc)
                tasks.append((f"surface/{sweep.name}", sweep_task))

        from tqdm import tqdm

        with tqdm(tasks, desc=cfg.name, unit="stage", disable=not self.progress, leave=False) as bar:
            for label, task in bar:
                bar.set_postfix_str(label)
                task()

        from .qa import apply_gates

        result.gates = apply_gates(cfg, result.outputs)
        result.files = self.assemble(result)
        return result

    # -- pack assembly ---------------------------------------------------------------
    def assemble(self, result: BuildResult) -> dict:
        from .pack.writer import assemble

        campaign, cfg = result.campaign, result.campaign.config
        models, qa = {}, {}
        for out in result.outputs.values():
            for key, doc in out.models.items():
                entry = {"key": key, "kind": doc["kind"], "name": doc.get("name", key), "file": model_file(key),
                         "validity": doc.get("validity")}
                models[key] = (entry, doc)
            for key, doc in out.qa.items():
                qa[key] = ({"key": key, "file": qa_file(key)}, doc)

        tables, table_index = {}, []

        def add_table(name: str, table):
            frame = table.frame.copy()
            frame.insert(0, "source_line", table.lines.astype("int64"))
            path = f"tables/{name}.parquet"
            tables[path] = frame
            table_index.append({"name": name, "file": path, "source": table.path, "rows": int(len(frame))})

        for t in campaign.windtunnel:
            add_table(f"windtunnel-{Path(t.path).stem}", t)
        for name, t in campaign.foils.items():
            add_table(f"foil-{name}", t)
        if campaign.hull is not None:
            add_table("hull", campaign.hull)
        for name, t in campaign.sweeps.items():
            add_table(f"sweep-{name}", t)

        units = {}
        for frame in tables.values():
            for column in frame.columns:
                _, suffix = split_unit(column)
                if suffix in UNITS:
                    units[column] = UNIT_NAMES[suffix]
        for _, doc in models.values():
            units.update(doc.get("units", {}))

        metadata = {
            "format_version": FORMAT_VERSION,
            "pack_version": UNRELEASED_VERSION,
            "campaign": {"name": cfg.name, "title": cfg.title, "synthetic": cfg.synthetic},
            "boat": cfg.boat.to_pack_dict(),
            "units": dict(sorted(units.items())),
            "models": [models[k][0] for k in sorted(models)],
            "qa": [qa[k][0] for k in sorted(qa)],
            "tables": sorted(table_index, key=lambda t: t["name"]),
            "missing": sorted(result.missing, key=lambda m: m["stage"]),
            "exclusions": [asdict(e) for e in campaign.exclusions],
            "gates": result.gates,
            "notes": sorted(n for out in result.outputs.values() for n in out.notes),
            "provenance": {
                "raw_files": campaign.raw_sha256,
                "code_version": _code_version(),
                "code_sha256": code_sha256("coefpack.pipeline.build"),
                "packages": package_versions(),
                "python": ".".join(platform.python_version_tuple()[:2]),
                "platform": platform_id(),  # where the bytes come from (docs/reproducibility.md)
                "settings": {"seed": 0, "campaign": _settings(cfg)},
            },
        }
        return assemble(metadata, models, qa, tables)


def _code_version() -> str:
    import coefpack

    return coefpack.__version__


def _settings(cfg) -> dict:
    doc = asdict(cfg)
    doc.pop("boat", None)
    return doc


def build_campaign(campaign_dir, out_dir=None, cache_dir=None, progress=False, stages=None) -> tuple[Path, BuildResult]:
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
    result = Build(campaign_dir, cache_dir=cache_dir, progress=progress, stages=stages).run()
    failed = [g for g in result.gates if g["status"] == "failed" and g["on_fail"] == "error"]
    if failed:
        raise CoefpackError("QA gate failed: " + "; ".join(g["message"] for g in failed))
    check_target(out, "pack", make_parents=default)
    write_atomic(result.files, out, verify=verify_folder)
    return out, result
