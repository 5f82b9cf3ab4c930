"""Do the foils' 95 % bands cover the generator's truth at the nominal rate? (issue 14 item 5)

For each demo foil, the CFD matrix is "run" again ``SEEDS`` times through the
demo generator (the same case inputs, heel 0, new CFD noise of the campaign's
relative standard deviation), the eq. 18-20 regression is refitted
(:func:`coefpack.pipeline.stages.foils.fit_foil`), and at every case the
truth's force areas are compared with the refit's band ``A -+ 1.96 SD``
(``FoilModel.force_areas(..., with_std=True)``). Twice: with the truth's
model-form terms (the demo's CFD: ``AL += k LW pitch``, ``AS += k pitch^2``,
``AD += k fly^2``, terms eq. 18-20 lack), and without them (the regression's
form is then right, and coverage should be nominal). Prints a table; writes
nothing.

Run it with ``python bench/bench_bands.py [--seeds N]`` from the repository root.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from coefpack.pipeline import records
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.pack.models.foil import FoilModel
from coefpack.pipeline.stages.foils import fit_foil
from coefpack.synthetic import nacra17 as n17
from coefpack.synthetic.write import FOIL_NOISE

ROOT = Path(__file__).resolve().parents[1]
AREAS = (("al_m2", "lift_n"), ("ad_m2", "drag_n"), ("as_m2", "side_n"))
Z95 = 1.959963984540054


def _truth(name: str, inputs: np.ndarray, model_form: bool):
    form = n17.FOIL_FORM[name] if model_form else dict.fromkeys(n17.FOIL_FORM[name], 0.0)
    return n17.foil_force_areas_true(n17.FOIL_PARAMS[name], form, *inputs.T, 0.0)


def foil_coverage(name: str, *, seeds: int, model_form: bool = True) -> dict:
    """Fraction of (draw, case) where the truth lies in the refit's 95 % band, per force area.

    Also ``mean_abs_z``: the mean ``|estimate - truth| / SD`` (0.80 for a
    correct normal band), a figure less coarse than the hit rate.
    """
    campaign = ingest(ROOT / "raw_data" / "nacra17-demo")
    config = next(f for f in campaign.config.foils if f.name == name)
    table = campaign.foils[name]
    inputs = table.frame[["u_mps", "leeway_deg", "pitch_deg", "fly_mm"]].to_numpy(float)
    truth = dict(zip((a for a, _ in AREAS), _truth(name, inputs, model_form)))
    q = 0.5 * n17.RHO_WATER * inputs[:, 0] ** 2
    hits = {a: [] for a, _ in AREAS}
    absz = {a: [] for a, _ in AREAS}
    for seed in range(seeds):
        rng = np.random.default_rng([n17.SEED, 77, 5000 + seed])
        frame = table.frame.copy()
        frame["heel_deg"] = 0.0
        for area, column in AREAS:
            frame[column] = truth[area] * q * (1 + rng.normal(0.0, FOIL_NOISE["rel_std"], q.size))
        fit = fit_foil(records.Table(path=table.path, frame=pd.DataFrame(frame), lines=table.lines, kind=table.kind),
                       config, campaign.config.boat, cv_folds=0)
        model = FoilModel.from_dict(next(iter(fit.models.values())))
        est = model.force_areas(*inputs.T, with_std=True, extrapolate=True)
        for area, _ in AREAS:
            z = (np.asarray(getattr(est, area)) - truth[area]) / np.asarray(getattr(est, f"{area}_std"))
            hits[area].append(float(np.mean(np.abs(z) <= Z95)))
            absz[area].append(float(np.mean(np.abs(z))))
    return {a: {"coverage": float(np.mean(hits[a])), "coverage_sd": float(np.std(hits[a], ddof=1)),
                "mean_abs_z": float(np.mean(absz[a]))} for a, _ in AREAS}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="noise draws per foil (default 20)")
    args = ap.parse_args()
    print("| foil | truth | area | 95 % band coverage | SD over draws | mean abs z (0.80 if right) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for name in ("daggerboard", "rudder"):
        for form in (False, True):
            for area, r in foil_coverage(name, seeds=args.seeds, model_form=form).items():
                label = "eq. 18-20 + model-form terms" if form else "eq. 18-20 only"
                print(f"| {name} | {label} | {area} | {100 * r['coverage']:.1f} % | {100 * r['coverage_sd']:.1f} % "
                      f"| {r['mean_abs_z']:.2f} |")


if __name__ == "__main__":
    main()
