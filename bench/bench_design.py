"""How well designed CFD runs reduce the foil regressions' uncertainty, measured by running them.

For each demo foil, ``coefpack design`` picks ``RUNS`` new cases; the demo
generator "runs" them (truth with model-form terms and CFD noise), the
regression is refitted, and the covariance reduction ``1 - (det C_after /
det C_before)^(1/p)`` is measured. The same for ``RUNS`` random candidates and
``RUNS`` space-filling (maximin) candidates, over ``SEEDS`` noise draws
(random sets redrawn per seed). For each demo sail set likewise: ``RUNS`` tunnel
angles, their points from the generator (trim and balance noise), the aero
stage refitted, and the reduction of ``CE``'s variance and of the curves' mean
posterior variance over the set's range measured from the refitted model.
Prints a table; nothing is written.

Run it with ``python bench/bench_design.py [--seeds N] [--family foil|aero|all]`` from the repository root.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from coefpack import load_pack
from coefpack.pipeline import records
from coefpack.pipeline.build import build_campaign
from coefpack.pipeline.design import covariance_reduction, design_foil, maximin
from coefpack.pipeline.design.aero import (design_aero, refit_with_points, target_angles, target_variances,
                                           variance_reduction)
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.stages.foils import fit_foil
from coefpack.synthetic.write import foil_runs, tunnel_points

ROOT = Path(__file__).resolve().parents[1]
RUNS = 8


def measure(name: str, seeds: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out, _ = build_campaign(ROOT / "raw_data" / "nacra17-demo", out_dir=Path(tmp) / "pack", stages=("foils",))
        pack = load_pack(out)
        campaign = ingest(ROOT / "raw_data" / "nacra17-demo")
    design = design_foil(pack, name=name, runs=RUNS)
    table = campaign.foils[name]
    config = next(f for f in campaign.config.foils if f.name == name)
    cov = lambda doc: {k: np.asarray(q["covariance"]) for k, q in doc["quantities"].items()}  # noqa: E731
    before = cov(pack.document(f"foil/{name}"))
    v = pack.foil(name).validity
    grid = design.candidates[maximin((design.candidates - v.lower) / (v.upper - v.lower), RUNS)]
    rng = np.random.default_rng(7)
    measured = {"designed": [], "random": [], "grid": []}
    for seed in range(seeds):
        sets = {"designed": design.cases(), "grid": grid,
                "random": design.candidates[rng.choice(design.candidates.shape[0], RUNS, replace=False)]}
        for label, cases in sets.items():
            extra = pd.DataFrame(foil_runs(name, cases, seed=seed))
            frame = pd.concat([table.frame, extra], ignore_index=True)
            lines = np.concatenate([table.lines, table.lines.max() + 1 + np.arange(len(extra))])
            doc = next(iter(fit_foil(records.Table(table.path, frame, lines, table.kind), config,
                                     campaign.config.boat, cv_folds=0).models.values()))
            measured[label].append(covariance_reduction(before, cov(doc)))
    predicted = {"designed": design.designed["overall"], "random": design.random_mean,
                 "grid": design.grid["overall"]}
    return {label: (predicted[label], float(np.mean(m)), float(np.std(m, ddof=1))) for label, m in measured.items()}


def measure_aero(sail_set: str, seeds: int) -> dict:
    """Predicted and measured (mean, SD over ``seeds`` draws) reductions of one sail set, per quantity too."""
    with tempfile.TemporaryDirectory() as tmp:
        out, _ = build_campaign(ROOT / "raw_data" / "nacra17-demo", out_dir=Path(tmp) / "pack", stages=("aero",))
        pack = load_pack(out)
    campaign = ingest(ROOT / "raw_data" / "nacra17-demo")
    design = design_aero(pack, sail_set=sail_set, runs=RUNS)
    model, quantities = pack.aero(sail_set), tuple(design.designed["per_quantity"])
    targets = target_angles(pack, sail_set=sail_set)
    before = target_variances(model, targets, quantities)
    grid = design.candidates[maximin(model.validity.scale(design.candidates), RUNS), 0]
    rng = np.random.default_rng(7)
    measured = {"designed": [], "random": [], "grid": []}
    for seed in range(seeds):
        sets = {"designed": design.cases()[:, 0], "grid": grid,
                "random": design.candidates[rng.choice(design.candidates.shape[0], RUNS, replace=False), 0]}
        for label, angles in sets.items():
            refit = refit_with_points(campaign, sail_set=sail_set, points=tunnel_points(sail_set, angles, seed=seed))
            measured[label].append(variance_reduction(before, target_variances(refit, targets, quantities)))
    predicted = {"designed": design.designed, "random": {"overall": design.random_mean}, "grid": design.grid}
    return {label: {"predicted": predicted[label]["overall"],
                    "mean": float(np.mean([m["overall"] for m in ms])),
                    "sd": float(np.std([m["overall"] for m in ms], ddof=1)),
                    "per_quantity": {q: float(np.mean([m["per_quantity"][q] for m in ms])) for q in quantities}}
            for label, ms in measured.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--family", choices=("foil", "aero", "all"), default="all")
    args = parser.parse_args()
    if args.family in ("foil", "all"):
        print(f"{'foil':12s} {'runs':8s} {'predicted':>10s} {'measured':>10s} {'sd':>8s}")
        for name in ("daggerboard", "rudder"):
            for label, (pred, mean, sd) in measure(name, args.seeds).items():
                print(f"{name:12s} {label:8s} {pred:10.2%} {mean:10.2%} {sd:8.2%}")
    if args.family in ("aero", "all"):
        print(f"{'sail set':12s} {'runs':8s} {'predicted':>10s} {'measured':>10s} {'sd':>8s}  measured per quantity")
        for sail_set in ("upwind", "downwind"):
            for label, r in measure_aero(sail_set, args.seeds).items():
                per = "  ".join(f"{q} {v:6.1%}" for q, v in r["per_quantity"].items())
                print(f"{sail_set:12s} {label:8s} {r['predicted']:10.2%} {r['mean']:10.2%} {r['sd']:8.2%}  {per}")


if __name__ == "__main__":
    main()
