"""The table of fitting stages: the one place :class:`~coefpack.pipeline.build.Build` learns what to run.

Each :class:`Stage` row names the stage (what ``coefpack build --stages``
selects), the model family of the pack keys it makes, the ``campaign.toml``
section it reads, its module, the stages it needs, and two functions of the
validated campaign: why it cannot run (``absent``) and its tasks (``tasks``).
A task is one cached fit (one foil, one sweep ...) that returns a JSON
document; ``output`` turns that document into the
:class:`~coefpack.pipeline.records.StageOutput` the pack writer stores.

Adding a stage is one module and one row here. The stage modules are imported
inside the row functions, so importing this table pulls in no fitting library;
the imports are plain ``from . import x`` statements so that
``cache.code_sha256`` (which follows imports through the AST) still hashes
every stage module into a pack's provenance.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Callable

from ..records import Campaign, StageOutput, TwistRates


@dataclass(frozen=True)
class Task:
    """One cached fit: ``compute()`` returns a JSON document.

    ``label`` keys the cache and the build's timings (``"foil/rudder"``);
    ``inputs`` (raw file hashes) and ``settings`` (the configuration the fit
    reads) make the cache key together with the stage module's code hash.
    """

    label: str
    inputs: dict
    settings: dict
    compute: Callable[[], dict]


@dataclass(frozen=True)
class Stage:
    """One row of the stage table (see the module docstring)."""

    name: str
    family: str
    section: str
    module: str
    absent: Callable[[Campaign], str | None]
    tasks: Callable[[Campaign, dict], list[Task]]
    output: Callable[[dict], StageOutput]
    needs: tuple[str, ...] = ()


def output_to_json(out: StageOutput) -> dict:
    """A stage output as the JSON document the cache stores."""
    return {"models": out.models, "qa": out.qa, "notes": list(out.notes)}


def output_from_json(doc: dict) -> StageOutput:
    return StageOutput(models=doc["models"], qa=doc["qa"], notes=tuple(doc["notes"]))


def twist_rates(doc: dict | None) -> dict | None:
    """The :class:`TwistRates` of every sail set in a twist document (``None`` without one)."""
    return None if doc is None else {k: TwistRates(**v) for k, v in doc["rates"].items()}


# -- twist: per-sail-set twist rates from the vortex lattice -------------------------
def _twist_absent(campaign: Campaign) -> str | None:
    sailplan = campaign.config.sailplan
    if sailplan is None:
        return "no [sailplan] in campaign.toml"
    if not sailplan.sail_sets:
        return "no [[sailplan.sail_set]] in campaign.toml says which sails of the sail plan make a sail set"
    return None


def _twist_tasks(campaign: Campaign, upstream: dict) -> list[Task]:
    from . import twist

    cfg = campaign.config

    def compute() -> dict:
        rates, qa = twist.fit_sail_set_rates(campaign.sailplan, cfg.boat, cfg.sailplan)
        return {"rates": {k: asdict(v) for k, v in rates.items()}, "qa": qa}
    return [Task("twist", {"sailplan": campaign.raw_sha256[cfg.sailplan.file]},
                 {"boat": asdict(cfg.boat), "sailplan": asdict(cfg.sailplan)}, compute)]


def _twist_output(doc: dict) -> StageOutput:
    return StageOutput(qa={f"twist/{k}": v for k, v in doc["qa"].items()})


# -- aero: wind-tunnel tables to one model per sail set (needs twist) -----------------
def _aero_tasks(campaign: Campaign, upstream: dict) -> list[Task]:
    from . import aero

    cfg, raw = campaign.config, campaign.raw_sha256
    twist_doc, twist_missing = upstream["twist"]
    rates = twist_rates(twist_doc)
    # Without rates the aero model says why, in the words the pack uses for the missing stage.
    reason = None if rates else (f"twist stage: {twist_missing}" if twist_missing else "twist stage did not run")
    settings = {"boat": asdict(cfg.boat), "windtunnel": asdict(cfg.windtunnel),
                "twist": {k: asdict(v) for k, v in rates.items()} if rates else None, "twist_missing": reason}
    return [Task("aero", {"files": {f: raw[f] for f in cfg.windtunnel.files}}, settings,
                 lambda: output_to_json(aero.fit_aero(campaign.windtunnel, cfg.boat, cfg.windtunnel, rates,
                                                      twist_missing_reason=reason)))]


# -- foils: one force-area regression per [[foil]] ------------------------------------
def _foil_tasks(campaign: Campaign, upstream: dict) -> list[Task]:
    from . import foils

    cfg = campaign.config

    def task(foil) -> Task:
        excluded = tuple(e for e in campaign.exclusions if e.path == foil.file)
        return Task(f"foil/{foil.name}", {"file": campaign.raw_sha256[foil.file]},
                    {"boat": asdict(cfg.boat), "foil": asdict(foil)},
                    lambda: output_to_json(foils.fit_foil(campaign.foils[foil.name], foil, cfg.boat, excluded)))
    return [task(foil) for foil in cfg.foils]


# -- hull: the resistance surface ------------------------------------------------------
def _hull_tasks(campaign: Campaign, upstream: dict) -> list[Task]:
    from . import hull

    cfg = campaign.config
    return [Task("hull", {"file": campaign.raw_sha256[cfg.hull.file]},
                 {"boat": asdict(cfg.boat), "hull": asdict(cfg.hull)},
                 lambda: output_to_json(hull.fit_hull(campaign.hull, cfg.hull, cfg.boat)))]


# -- sweeps: one response surface per [[sweep]] -----------------------------------------
SWEEP_SEED = 0


def _fit_sweep(table, config) -> dict:
    from . import sweeps  # scipy.interpolate (0.5 s): imported by a fit, not by a build that finds it cached

    return output_to_json(sweeps.fit_sweep(table, config, seed=SWEEP_SEED))


def _sweep_tasks(campaign: Campaign, upstream: dict) -> list[Task]:
    from . import panel_sweep

    def task(sweep) -> Task:
        return Task(f"surface/{sweep.name}", {"file": campaign.raw_sha256[sweep.file]},
                    {"sweep": asdict(sweep), "seed": SWEEP_SEED},
                    lambda: _fit_sweep(campaign.sweeps[sweep.name], sweep))
    # [[panel_sweep]]: the panel_sweep stage's generated tables, fitted as a [[sweep]] of them would be
    generated = (upstream.get("panel_sweep") or (None, None))[0] or {"tables": {}}

    def panel_task(config) -> Task:
        from ..cache import code_sha256

        doc = generated["tables"][config.name]
        # the key holds the code that turns the rows into a table too (the stage key hashes sweeps' only)
        return Task(f"surface/{config.name}", {"panel_sweep": panel_sweep.table_sha256(doc)},
                    {"sweep": asdict(panel_sweep.sweep_config(config, doc)), "seed": SWEEP_SEED,
                     "table_code": code_sha256("coefpack.pipeline.stages.panel_sweep")},
                    lambda: _fit_sweep(panel_sweep.sweep_table(config, doc), panel_sweep.sweep_config(config, doc)))
    return [task(sweep) for sweep in campaign.config.sweeps] + [
        panel_task(c) for c in campaign.config.panel_sweeps if c.name in generated["tables"]]


# -- panel_sweep: the lattice over each [[panel_sweep]]'s trim grid (fitted by sweeps) -----
def _panel_sweep_tasks(campaign: Campaign, upstream: dict) -> list[Task]:
    from . import panel_sweep

    cfg = campaign.config
    if not cfg.panel_sweeps:
        return []
    return [Task("panel_sweep", {"sailplan": campaign.raw_sha256[cfg.sailplan.file]},
                 {"sailplan": asdict(cfg.sailplan), "panel_sweeps": [asdict(c) for c in cfg.panel_sweeps]},
                 lambda: panel_sweep.run_panel_sweeps(campaign))]


def _panel_sweep_output(doc: dict) -> StageOutput:
    return StageOutput(qa={f"panel-sweep/{k}": v for k, v in doc["tables"].items()})


def _missing_section(attribute: str, section: str) -> Callable[[Campaign], str | None]:
    """``absent`` of a stage that runs whenever its campaign section is present (and not empty)."""
    return lambda campaign: None if getattr(campaign.config, attribute) else f"no {section} in campaign.toml"


#: In run order: a stage's ``needs`` come before it.
STAGES: tuple[Stage, ...] = (
    Stage("twist", "twist", "[sailplan]", "coefpack.pipeline.stages.twist", _twist_absent, _twist_tasks,
          output=_twist_output),
    Stage("aero", "aero", "[windtunnel]", "coefpack.pipeline.stages.aero",
          _missing_section("windtunnel", "[windtunnel]"), _aero_tasks, output=output_from_json, needs=("twist",)),
    Stage("foils", "foil", "[[foil]]", "coefpack.pipeline.stages.foils",
          _missing_section("foils", "[[foil]]"), _foil_tasks, output=output_from_json),
    Stage("hull", "hull", "[hull]", "coefpack.pipeline.stages.hull",
          _missing_section("hull", "[hull]"), _hull_tasks, output=output_from_json),
    # Runs (with no task) on every campaign without [[panel_sweep]], so it is never listed as missing.
    Stage("panel_sweep", "panel_sweep", "[[panel_sweep]]", "coefpack.pipeline.stages.panel_sweep",
          lambda campaign: None, _panel_sweep_tasks, output=_panel_sweep_output),
    Stage("sweeps", "surface", "[[sweep]]", "coefpack.pipeline.stages.sweeps",
          lambda c: None if c.config.panel_sweeps else _missing_section("sweeps", "[[sweep]]")(c), _sweep_tasks,
          output=output_from_json, needs=("panel_sweep",)),
)
STAGE_NAMES: tuple[str, ...] = tuple(s.name for s in STAGES)
