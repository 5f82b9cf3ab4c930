"""How well designed CFD runs reduce the foil regressions' uncertainty, measured by running them.

For each demo foil, ``coefpack design`` picks ``RUNS`` new cases; the demo
generator "runs" them (truth with model-form terms and CFD noise), the
regression is refitted, and the covariance reduction ``1 - (det C_after /
det C_before)^(1/p)`` is measured. The same for ``RUNS`` random candidates and
``RUNS`` space-filling (maximin) candidates, over ``SEEDS`` noise draws
(random sets redrawn per seed). Prints a table; nothing is written.

Run it with ``python bench/bench_design.py [--seeds N]`` from the repository root.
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
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.stages.foils import fit_foil
from coefpack.synthetic.write import foil_runs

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    print(f"{'foil':12s} {'runs':8s} {'predicted':>10s} {'measured':>10s} {'sd':>8s}")
    for name in ("daggerboard", "rudder"):
        for label, (pred, mean, sd) in measure(name, args.seeds).items():
            print(f"{name:12s} {label:8s} {pred:10.2%} {mean:10.2%} {sd:8.2%}")


if __name__ == "__main__":
    main()
