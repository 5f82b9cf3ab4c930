"""``coefpack vpp PACK --boat BOAT.toml --tws-kts ... [--twa-deg ...] [--vmg]``: polars from a pack.

Registered in ``coefpack.pipeline.cli.PLUGINS``. Writes into ``--out``:

* ``polar.parquet`` / ``polar.csv`` -- one row per (TWS, TWA): the fastest
  feasible sail set, every free variable, residuals, flags (``--twa-deg``);
* ``vmg.parquet`` / ``vmg.csv`` -- upwind and downwind VMG optima per TWS (``--vmg``);
* ``polar.png`` (seed 000 Fig. 17, with the VMG targets), ``trim_twa.png`` (flat,
  twist, heel, crew and rudder against TWA), ``vmg.png`` (Fig. 18), ``trim.png``
  (Figs. 20-21).

With ``--bands`` every row also carries ``u_kts_std, vmg_kts_std`` (linearized),
``u_kts_std_mc, vmg_kts_std_mc`` (``--band-samples`` sampled packs) and
``u_var_share_foils|sails|hull`` (:mod:`coefpack.vpp.bands`); the polar and VMG
plots shade the 95 % bands.

Points run in parallel: a ``ProcessPoolExecutor`` over ``--workers`` (default:
every core), or a Dask cluster's executor with ``--scheduler ADDRESS``.
Exit 1 with one line for bad input (pack, boat file, a TWS the pack cannot
serve); infeasible points do not fail the run, they are marked and counted.
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
from pathlib import Path

from coefpack.cli_args import finite_float
from coefpack.hooks import register

from .errors import VppError


def _vmg_change(pack_a, pack_b, boat_path: Path, tws_kts) -> list:
    """The ``diff.vmg_change`` hook of ``coefpack diff --boat`` (coefpack/hooks.py)."""
    from .boat import load_boat
    from .compare import vmg_change

    return vmg_change(pack_a, pack_b, load_boat(boat_path), tws_kts, bands=True)


def _vmg_sensitivities(pack, boat_path: Path, tws_kts, key: str) -> dict:
    """The ``design.vmg_sensitivities`` hook of ``coefpack design --for vmg`` (coefpack/hooks.py)."""
    from .bands import vmg_sensitivities
    from .boat import load_boat

    return vmg_sensitivities(pack, load_boat(boat_path), tws_kts, key)


def add_parser(subparsers) -> None:
    """Register ``vpp`` on the ``coefpack`` command, and the VMG comparison ``coefpack diff --boat`` asks for."""
    register("diff.vmg_change", _vmg_change)
    register("design.vmg_sensitivities", _vmg_sensitivities)
    p = subparsers.add_parser("vpp", help="velocity prediction from a pack: polar, VMG, trim (docs/vpp.md)")
    p.add_argument("pack", type=Path, help="pack folder or archive")
    p.add_argument("--boat", type=Path, required=True, help="boat file (TOML, docs/vpp.md)")
    # Head to wind (TWA 0) has no equilibrium with drive from the sails; a calm has no polar.
    p.add_argument("--tws-kts", type=finite_float(0.0, 100.0, lo_open=True), nargs="+", required=True, metavar="TWS",
                   help="true wind speeds, kts")
    p.add_argument("--twa-deg", type=finite_float(0.0, 180.0, lo_open=True), nargs="*", default=[], metavar="TWA",
                   help="true wind angles of the speed polar, deg, in (0, 180]")
    p.add_argument("--vmg", action="store_true", help="also optimize VMG upwind and downwind (TWA free)")
    p.add_argument("--out", type=Path, default=Path("vpp-out"), help="output folder (default vpp-out/)")
    p.add_argument("--workers", type=int, default=None, help="worker processes (default: every core)")
    p.add_argument("--scheduler", default=None, metavar="DASK_ADDRESS",
                   help="run the points on a Dask distributed cluster (needs dask[distributed])")
    p.add_argument("--starts", type=int, default=None, help="multistart points (default: the boat file's)")
    p.add_argument("--seed", type=int, default=None, help="Sobol seed (default: the boat file's)")
    p.add_argument("--method", choices=("SLSQP", "trust-constr"), default=None,
                   help="optimizer (default: the boat file's)")
    p.add_argument("--bands", action="store_true",
                   help="standard deviations of boat speed and VMG from the pack's covariances, linearized "
                        "and Monte Carlo (docs/uncertainty.md)")
    p.add_argument("--band-samples", type=int, default=16, metavar="K",
                   help="Monte Carlo packs drawn for --bands (default 16; 0: linearized only)")
    p.add_argument("--band-seed", type=int, default=0, help="seed of the --bands draws (default 0)")
    p.add_argument("--json", action="store_true", help="print every point and the files written as JSON")


class ProgressExecutor:
    """``map`` of an executor (or of this process when ``inner`` is None) behind a tqdm bar over the points.

    ``run_conditions`` only calls ``executor.map``; the bar ticks as each point's
    result arrives, in order. The bar goes to stderr and only on a terminal.
    """

    def __init__(self, inner, *, total: int | None = None, enabled: bool, file=None):
        self.inner, self.total, self.enabled, self.file = inner, total, enabled, file

    def map(self, fn, *iterables):
        from tqdm import tqdm

        items = list(zip(*iterables))
        results = self.inner.map(fn, *zip(*items)) if self.inner is not None else (fn(*a) for a in items)
        with tqdm(total=len(items), desc="vpp", unit="point", disable=not self.enabled, leave=False,
                  file=self.file) as bar:
            for r in results:
                bar.update(1)
                yield r


def _json_value(v):
    # Infeasible points carry NaN; JSON has no NaN, so they are null.
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v.item() if hasattr(v, "item") else v


def _dask_executor(address: str):
    try:
        from dask.distributed import Client
    except ImportError:
        raise VppError("--scheduler needs dask[distributed] (pip install 'coefpack[dask]')") from None
    try:
        client = Client(address)
    except (OSError, TimeoutError, ValueError) as exc:
        raise VppError(f"--scheduler {address}: cannot connect ({exc})") from None
    return client, client.get_executor()


def write_table(records: list[dict], stem: Path) -> list[Path]:
    """``stem.parquet`` and ``stem.csv`` of the records (columns in record order)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = list(records[0])
    table = pa.table({c: [r[c] for r in records] for c in cols})
    pq.write_table(table, stem.with_suffix(".parquet"))
    with open(stem.with_suffix(".csv"), "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(cols)
        for r in records:
            w.writerow([repr(v) if isinstance(v, float) else v for v in (r[c] for c in cols)])
    return [stem.with_suffix(".parquet"), stem.with_suffix(".csv")]


def _summary_line(r: dict) -> str:
    what = (f"TWA {r['twa_deg']:5.1f}" if r["objective"] == "speed"
            else f"VMG {'up  ' if r['direction'] > 0 else 'down'} at TWA {r['twa_deg']:5.1f}")
    if not r["feasible"]:
        return f"  TWS {r['tws_kts']:4.1f} {what}: INFEASIBLE - {r['message']}"
    flags = [] if r["converged"] else ["not converged"]
    if r["limited_by"]:
        flags.append("at " + r["limited_by"])
    state = "flying" if r["flying"] else "hull in water"
    return (f"  TWS {r['tws_kts']:4.1f} {what}: {r['u_kts']:5.2f} kts ({r['speed_ratio']:.2f} TWS), "
            f"VMG {r['vmg_kts']:6.2f} kts, {state}, sail_set {r['sail_set']}, crew_y {r['crew_y_m']:+.2f} m, "
            f"rudder {r['rudder_angle_deg']:+.1f} deg" + (f" [{'; '.join(flags)}]" if flags else "") + _band_text(r))


def _band_text(r: dict) -> str:
    """`` +- SD`` of boat speed and VMG (linearized, Monte Carlo) and the largest variance share."""
    if "u_kts_std" not in r or r["u_kts_std"] != r["u_kts_std"]:
        return ""
    shares = {k[len("u_var_share_"):]: v for k, v in r.items() if k.startswith("u_var_share_")}
    top = max(sorted(shares), key=lambda k: shares[k]) if shares else None
    mc = f" (MC {r['u_kts_std_mc']:.3f}/{r['vmg_kts_std_mc']:.3f})" if "u_kts_std_mc" in r else ""
    return (f"; SD u/VMG {r['u_kts_std']:.3f}/{r['vmg_kts_std']:.3f} kts{mc}"
            + (f", {100 * shares[top]:.0f} % of it {top}" if top else ""))


def _progress_executor(executor, workers, *, enabled: bool):
    """``(pool to shut down or None, executor for polar)``: a bar over the points on a terminal."""
    if not enabled:
        return None, executor
    if executor is None and (workers or os.cpu_count() or 1) > 1:
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(max_workers=workers or os.cpu_count())
        return pool, ProgressExecutor(pool, enabled=True)
    return None, ProgressExecutor(executor, enabled=True)


def run(args) -> int:
    from coefpack import load_pack
    from coefpack.pipeline.outputs import check_target

    from . import plots  # noqa: F401  (here: a missing plotting library fails before any solve)
    from .boat import load_boat
    from .models import models_from_pack

    _check_args(args)
    boat = load_boat(args.boat)
    check_target(args.out, "polar")  # before the pack and any solve: a wrong --out fails at once
    pack = load_pack(args.pack)
    models = models_from_pack(pack, boat)
    quiet = args.quiet or args.json
    for note in models.notes if not quiet else ():
        print(f"note: {note}")
    records = _solve(args, pack, boat, models, progress=not quiet and sys.stderr.isatty())
    title = f"{pack.campaign} {pack.version}{' (SYNTHETIC data)' if pack.synthetic else ''}, {boat.name}"
    written = _write(records, Path(args.out), title)
    if args.json:
        print(json.dumps({"points": [{k: _json_value(v) for k, v in r.items()} for r in records],
                          "written": [str(p) for p in written]}, indent=1, allow_nan=False))
        return 0
    for r in records if not args.quiet else ():
        print(_summary_line(r))
    n_bad = sum(not r["feasible"] for r in records)
    n_lim = sum(bool(r["limited_by"]) for r in records)
    print(f"{len(records)} points: {len(records) - n_bad} feasible, {n_bad} infeasible, "
          f"{n_lim} at a model validity bound; wrote {', '.join(str(p) for p in written)}")
    return 0


def _check_args(args) -> None:
    """Refuse option values the parser cannot (one line each, before any file is read)."""
    for name, v in (("--workers", args.workers), ("--starts", args.starts)):
        if v is not None and v < 1:
            raise VppError(f"{name} must be at least 1 (got {v})")
    if args.band_samples < 0 or args.band_samples == 1:
        raise VppError(f"--band-samples must be 0 (linearized only) or at least 2 (got {args.band_samples})")
    if not args.twa_deg and not args.vmg:
        raise VppError("give --twa-deg angles for a speed polar, or --vmg, or both")


def _solve(args, pack, boat, models, *, progress: bool) -> list[dict]:
    """The polar's records (with their bands when asked), on Dask, a process pool or this process."""
    from .polar import polar

    client, executor = _dask_executor(args.scheduler) if args.scheduler else (None, None)
    pool, bar = _progress_executor(executor, args.workers, enabled=progress)
    try:
        records = polar(models, boat, sorted(set(args.tws_kts)), sorted(set(args.twa_deg)), vmg=args.vmg,
                        executor=bar, workers=args.workers, starts=args.starts, seed=args.seed,
                        method=args.method)
        if args.bands:
            from .bands import polar_bands

            records = polar_bands(pack, boat, records, samples=args.band_samples, seed=args.band_seed,
                                  method=args.method, executor=executor, workers=args.workers)
    finally:
        if pool is not None:
            pool.shutdown()
        if client is not None:
            client.close()
    return records


def _write(records: list[dict], out: Path, title: str) -> list[Path]:
    """The speed and VMG tables and their plots in ``out``; the paths written."""
    from . import plots

    out.mkdir(parents=True, exist_ok=True)
    speed = [r for r in records if r["objective"] == "speed"]
    vmg = [r for r in records if r["objective"] == "vmg"]
    written = []
    if speed:
        written += write_table(speed, out / "polar")
        written.append(plots.plot_polar(speed, out / "polar.png", title=f"Velocity polar: {title}", vmg_records=vmg))
        written.append(plots.plot_trim_twa(speed, out / "trim_twa.png", title=f"Trim against TWA: {title}"))
    if vmg:
        written += write_table(vmg, out / "vmg")
        written.append(plots.plot_vmg(vmg, out / "vmg.png", title=f"VMG optima: {title}"))
        written.append(plots.plot_trim(vmg, out / "trim.png", title=f"Trim at the VMG optima: {title}"))
    return written
