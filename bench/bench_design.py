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
With ``--family vmg``: the daggerboard's cases designed for the VMG optima at
TWS 6, 10 and 14 kts (``--for vmg``), beside the D-optimal, random and grid
cases, each run and refitted the same way, measured as the cut in the summed
first-order variance of the VMG optima, ``sum_j g_j^T C g_j``.
With ``--family surface``: the real DSYHS tank series (``raw_data/dsyhs``,
std ``mean`` of varying + GP) built once, and ``RUNS`` new sweep points
(hull forms and Froude numbers) designed for its integrated prediction
variance beside ``RUNS`` random and ``RUNS`` maximin points: predicted cuts
(no tank can run them here), and the design's wall time.
Prints a table; nothing is written.

Run it with ``python bench/bench_design.py [--seeds N] [--family foil|aero|vmg|surface|all]`` from the repository
root.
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
from coefpack.pipeline.design import FOIL_INPUTS, covariance_reduction, design_foil, maximin
from coefpack.pipeline.design.aero import (design_aero, refit_with_points, target_angles, target_variances,
                                           variance_reduction)
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.stages.foils import fit_foil
from coefpack.synthetic.write import foil_runs, tunnel_points

ROOT = Path(__file__).resolve().parents[1]
RUNS = 8


def demo(stages: tuple[str, ...]):
    """The demo pack built with ``stages`` (held in memory) and the ingested campaign."""
    with tempfile.TemporaryDirectory() as tmp:
        out, _ = build_campaign(ROOT / "raw_data" / "nacra17-demo", out_dir=Path(tmp) / "pack", stages=stages)
        pack = load_pack(out)
    return pack, ingest(ROOT / "raw_data" / "nacra17-demo")


def refit_covariances(campaign, name: str, cases: np.ndarray, seed: int) -> dict:
    """The foil's force-area covariances refitted with ``cases`` run by the generator (noise draw ``seed``)."""
    table, config = campaign.foils[name], next(f for f in campaign.config.foils if f.name == name)
    extra = pd.DataFrame(foil_runs(name, cases, seed=seed))
    frame = pd.concat([table.frame, extra], ignore_index=True)
    lines = np.concatenate([table.lines, table.lines.max() + 1 + np.arange(len(extra))])
    doc = next(iter(fit_foil(records.Table(table.path, frame, lines, table.kind), config,
                             campaign.config.boat, cv_folds=0).models.values()))
    return {k: np.asarray(q["covariance"]) for k, q in doc["quantities"].items()}


def measure(name: str, seeds: int) -> dict:
    pack, campaign = demo(("foils",))
    design = design_foil(pack, name=name, runs=RUNS)
    before = {k: np.asarray(q["covariance"]) for k, q in pack.document(f"foil/{name}")["quantities"].items()}
    v = pack.foil(name).validity
    grid = design.candidates[maximin((design.candidates - v.lower) / (v.upper - v.lower), RUNS)]
    rng = np.random.default_rng(7)
    measured = {"designed": [], "random": [], "grid": []}
    for seed in range(seeds):
        sets = {"designed": design.cases(), "grid": grid,
                "random": design.candidates[rng.choice(design.candidates.shape[0], RUNS, replace=False)]}
        for label, cases in sets.items():
            measured[label].append(covariance_reduction(before, refit_covariances(campaign, name, cases, seed)))
    predicted = {"designed": design.designed["overall"], "random": design.random_mean,
                 "grid": design.grid["overall"]}
    return {label: (predicted[label], float(np.mean(m)), float(np.std(m, ddof=1))) for label, m in measured.items()}


def measure_aero(sail_set: str, seeds: int) -> dict:
    """Predicted and measured (mean, SD over ``seeds`` draws) reductions of one sail set, per quantity too."""
    pack, campaign = demo(("aero",))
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


def measure_vmg(seeds: int, tws_kts=(6.0, 10.0, 14.0)) -> dict:
    """Predicted and measured cuts of the VMG optima's summed variance by 8 daggerboard cases of each kind."""
    from coefpack.pipeline.design.criteria import augment
    from coefpack.pipeline.design.foil import foil_candidates
    from coefpack.pipeline.design.vmg import vmg_information
    from coefpack.vpp.bands import vmg_sensitivities
    from coefpack.vpp.boat import default_boat_path, load_boat

    name = "daggerboard"
    pack, campaign = demo(("aero", "foils", "hull"))
    sens = vmg_sensitivities(pack, load_boat(default_boat_path()), list(tws_kts), f"foil/{name}")
    foil = pack.foil(name)
    candidates = foil_candidates(pack, name=name)
    info = vmg_information(foil, candidates, parameters=sens["parameters"], gradient_kts=sens["gradient_kts"])
    design = augment(model=f"foil/{name}", info=info, candidates=candidates,
                     scaled=foil.validity.scale(candidates), inputs=FOIL_INPUTS, runs=RUNS)
    d_opt = design_foil(pack, name=name, runs=RUNS)
    before = {k: np.asarray(q["covariance"]) for k, q in pack.document(f"foil/{name}")["quantities"].items()}
    column = {n: i for i, n in enumerate(sens["parameters"])}

    def variance(cov: dict) -> float:
        return sum(float(np.sum(g * (g @ np.asarray(c)))) for key, c in cov.items()
                   for g in [sens["gradient_kts"][:, [column[n] for n in foil.covariance(key)[0]]]])

    grid = candidates[maximin(foil.validity.scale(candidates), RUNS)]
    chosen = {"for vmg": design.cases(), "D-optimal": d_opt.cases(), "grid": grid}
    predicted = {k: info.reduction(np.flatnonzero((candidates[:, None, :] == c[None]).all(-1).any(1)))["overall"]
                 for k, c in chosen.items()} | {"random": design.random_mean}
    rng = np.random.default_rng(7)
    measured = {k: [] for k in predicted}
    for seed in range(seeds):
        sets = chosen | {"random": candidates[rng.choice(candidates.shape[0], RUNS, replace=False)]}
        for label, cases in sets.items():
            measured[label].append(1.0 - variance(refit_covariances(campaign, name, cases, seed)) / variance(before))
    sd = [float(np.sqrt(sum(np.sum(r[j] ** 2) for r in info.r))) for j in range(len(sens["optima"]))]
    return {"optima": [(o["tws_kts"], o["direction"], s) for o, s in zip(sens["optima"], sd)],
            "rows": {k: (predicted[k], float(np.mean(m)), float(np.std(m, ddof=1))) for k, m in measured.items()}}


def measure_surface(repeats: int = 3) -> dict:
    """dsyhs's surface/rr: predicted integrated-variance cuts of designed, random and maximin points, time."""
    import time

    from coefpack.pipeline.design.surface import design_surface

    with tempfile.TemporaryDirectory() as tmp:
        out, _ = build_campaign(ROOT / "raw_data" / "dsyhs", out_dir=Path(tmp) / "pack")
        pack = load_pack(out)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        design = design_surface(pack, name="rr", runs=RUNS)
        times.append(time.perf_counter() - start)
    return {"design": design, "seconds": min(times)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--family", choices=("foil", "aero", "vmg", "surface", "all"), default="all")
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
    if args.family in ("vmg", "all"):
        r = measure_vmg(args.seeds)
        print("VMG optima (TWS kts, direction, SD from foil/daggerboard kts): "
              + ", ".join(f"({t:g}, {d:+d}, {s:.4f})" for t, d, s in r["optima"]))
        print(f"{'daggerboard':12s} {'cases':10s} {'predicted':>10s} {'measured':>10s} {'sd':>8s}  (VMG variance cut)")
        for label, (pred, mean, sd) in r["rows"].items():
            print(f"{'daggerboard':12s} {label:10s} {pred:10.2%} {mean:10.2%} {sd:8.2%}")
    if args.family in ("surface", "all"):
        r = measure_surface()
        d = r["design"]
        print(f"surface/rr (dsyhs), {RUNS} points from {d.candidates.shape[0]} candidates, "
              f"predicted cut of the integrated variance; design {r['seconds']:.2f} s (best of 3)")
        print(f"{'surface/rr':12s} {'designed':8s} {d.designed['overall']:10.2%}")
        print(f"{'surface/rr':12s} {'random':8s} {d.random_mean:10.2%} +- {d.random_std:.2%}")
        print(f"{'surface/rr':12s} {'maximin':8s} {d.grid['overall']:10.2%}")


if __name__ == "__main__":
    main()
