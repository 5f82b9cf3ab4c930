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

``--polar-coverage --draws N``: the polar's own bands (issue 14 item 5). Each
draw re-"runs" the wind tunnel (every set's angles, new trim and balance
noise) and both foils' CFD matrices (new 1.5 % noise) through the generator,
refits the aero and foil stages, and solves the VPP at ``COVERAGE_POINTS``
with linearized bands; the truth polar is the VPP on the same fits of
near-noise-free data (``TRUTH_NOISE`` times the campaign's noise). The hull is
the campaign's in both. Prints the hit rate of the 95 % band per point, against
the truth's optimum and against the truth re-solved in each draw's own sail
set and mode, with its binomial standard error; ``--redraw aero`` or
``--redraw foils`` runs one family's data again and keeps the truth's fit of
the other.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
import pandas as pd

from coefpack.pipeline import records
from coefpack.pipeline.ingest import ingest
from coefpack.pipeline.pack.models.foil import FoilModel
from coefpack.pipeline.stages.foils import fit_foil
from coefpack.synthetic import nacra17 as n17
from coefpack.synthetic.write import FOIL_NOISE, foil_runs, tunnel_points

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


COVERAGE_TWS_KTS = (10.0,)
COVERAGE_TWA_DEG = (60.0, 90.0, 140.0)   # and the VMG optima at the same TWS
TRUTH_NOISE = 0.02


TRUTH_SEED = 10_000
FAMILIES = ("aero", "foils")


def redrawn_pack(base, campaign, *, seed: int, noise_scale: float, redraw=FAMILIES):
    """``base`` with its aero and foil models refitted on data the generator ran again (draw ``seed``).

    Families not in ``redraw`` are fitted on the truth's data (``TRUTH_SEED``, ``TRUTH_NOISE``).
    """
    from coefpack.pipeline.pack.sample import SampledPack
    from coefpack.pipeline.stages.aero import fit_aero

    def draw(family):
        return (seed, noise_scale) if family in redraw else (TRUTH_SEED, TRUTH_NOISE)

    tables = []
    for t in campaign.windtunnel:
        sets = t.frame["sail_set"].to_numpy()
        parts = [pd.DataFrame(tunnel_points(s, t.frame["awa_deg"].to_numpy()[sets == s], seed=draw("aero")[0],
                                            noise_scale=draw("aero")[1])) for s in sorted(set(sets))]
        frame = pd.concat(parts, ignore_index=True)[list(t.frame.columns)]
        tables.append(records.Table(t.path, frame, t.lines[:len(frame)], t.kind))
    cfg = campaign.config
    docs = dict(fit_aero(tuple(tables), cfg.boat, cfg.windtunnel, None, "not refitted").models)
    for foil in cfg.foils:
        table = campaign.foils[foil.name]
        frame = table.frame.copy()
        frame["heel_deg"] = 0.0
        runs = foil_runs(foil.name, frame[["u_mps", "leeway_deg", "pitch_deg", "fly_mm"]].to_numpy(float),
                         seed=draw("foils")[0], noise_scale=draw("foils")[1])
        for column in ("lift_n", "drag_n", "side_n"):
            frame[column] = runs[column]
        docs.update(fit_foil(records.Table(table.path, frame, table.lines, table.kind), foil, cfg.boat,
                             cv_folds=0).models)
    return SampledPack(base, docs)


def polar_coverage(draws: int, redraw=FAMILIES) -> dict:
    """Hits of the truth polar by each draw's 95 % bands, per point (boat speed; VMG at the VMG optima).

    Twice: against the truth's own optimum, and against the truth re-solved in
    the draw's sail set and mode (from the draw's optimum): a band covers how
    far the optimum moves within its condition, not a switch of mode or set
    (docs/uncertainty.md); ``switches`` counts the draws whose condition differs.
    """
    import tempfile

    from coefpack import load_pack
    from coefpack.pipeline.build import build_campaign
    from coefpack.vpp.bands import condition_of, polar_bands, resolve
    from coefpack.vpp.boat import default_boat_path, load_boat
    from coefpack.vpp.models import models_from_pack
    from coefpack.vpp.polar import polar
    from coefpack.vpp.solve import KNOT_MPS

    campaign = ingest(ROOT / "raw_data" / "nacra17-demo")
    boat = load_boat(default_boat_path())
    with tempfile.TemporaryDirectory() as tmp:
        out, _ = build_campaign(ROOT / "raw_data" / "nacra17-demo", out_dir=Path(tmp) / "pack",
                                stages=("aero", "foils", "hull"))
        base = load_pack(out)

    def solve(pack, bands: bool) -> dict:
        recs = polar(models_from_pack(pack, boat), boat, COVERAGE_TWS_KTS, COVERAGE_TWA_DEG, vmg=True)
        recs = polar_bands(pack, boat, recs, samples=0) if bands else recs
        return {(r["tws_kts"], r["twa_deg"] if r["objective"] == "speed" else r["direction"], r["objective"]): r
                for r in recs if r["feasible"]}

    truth_models = models_from_pack(redrawn_pack(base, campaign, seed=TRUTH_SEED, noise_scale=TRUTH_NOISE), boat)
    truth = solve(redrawn_pack(base, campaign, seed=TRUTH_SEED, noise_scale=TRUTH_NOISE), bands=False)
    z = {k: {"optimum": [], "same condition": [], "switches": 0} for k in truth}
    for seed in range(draws):
        for key, r in solve(redrawn_pack(base, campaign, seed=seed, noise_scale=1.0, redraw=redraw),
                            bands=True).items():
            q = "u" if key[2] == "speed" else "vmg"
            sd = r[f"{q}_kts_std"]
            if key not in truth or not (sd == sd and sd > 0):
                continue
            same = resolve(truth_models, boat, condition_of(r, boat), r, boat.solver_method)
            z[key]["optimum"].append((r[f"{q}_mps"] - truth[key][f"{q}_mps"]) / KNOT_MPS / sd)
            if same["feasible"]:
                z[key]["same condition"].append((r[f"{q}_mps"] - same[f"{q}_mps"]) / KNOT_MPS / sd)
            z[key]["switches"] += (r["sail_set"], r["mode"]) != (truth[key]["sail_set"], truth[key]["mode"])
    return {k: {"truth_kts": truth[k][("u" if k[2] == "speed" else "vmg") + "_mps"] / KNOT_MPS,
                "truth_condition": f"{truth[k]['sail_set']} {truth[k]['mode']}", "switches": v["switches"],
                **{against: {"n": len(v[against]), "coverage": float(np.mean(np.abs(v[against]) <= Z95)),
                             "mean_z": float(np.mean(v[against]))}
                   for against in ("optimum", "same condition") if v[against]}} for k, v in z.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="noise draws per foil (default 20)")
    ap.add_argument("--polar-coverage", action="store_true", help="coverage of the polar's bands instead")
    ap.add_argument("--draws", type=int, default=10, help="noise draws of the campaign for --polar-coverage")
    ap.add_argument("--redraw", nargs="+", choices=FAMILIES, default=list(FAMILIES),
                    help="families whose data each draw runs again (the others keep the truth's fit)")
    args = ap.parse_args()
    if args.polar_coverage:
        print(f"redrawn: {', '.join(args.redraw)}; {args.draws} draws")
        print("| point | truth (kts, condition) | draws | mode or set switches | coverage vs the truth's optimum "
              "| vs the truth in the draw's condition | mean z (optimum / condition) |")
        print("| --- | --- | --- | --- | --- | --- | --- |")
        total = {"optimum": [], "same condition": []}
        for (tws, where, objective), r in polar_coverage(args.draws, tuple(args.redraw)).items():
            label = f"TWS {tws:g}, " + (f"TWA {where:g} u" if objective == "speed" else
                                        ("VMG up" if where > 0 else "VMG down"))
            cells = []
            for against in total:
                c = r.get(against, {"n": 0, "coverage": float("nan"), "mean_z": float("nan")})
                total[against] += [c["coverage"]] * c["n"]
                cells.append(c)
            print(f"| {label} | {abs(r['truth_kts']):.3f} {r['truth_condition']} | {cells[0]['n']} | {r['switches']} "
                  f"| {100 * cells[0]['coverage']:.0f} % | {100 * cells[1]['coverage']:.0f} % of {cells[1]['n']} "
                  f"| {cells[0]['mean_z']:+.2f} / {cells[1]['mean_z']:+.2f} |")
        for against, hits in total.items():
            p = float(np.mean(hits))  # the SE is the rate's if it is nominal
            print(f"all points vs the truth's {against}: {100 * p:.1f} % of {len(hits)} "
                  f"(binomial SE at 95 %: {100 * math.sqrt(0.95 * 0.05 / len(hits)):.1f} %)")
        return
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
