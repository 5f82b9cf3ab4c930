"""What a pack change does on the water: the change in optimal VMG between two packs.

Used by ``coefpack diff A B --boat BOAT.toml``::

    from coefpack.vpp.compare import vmg_change
    rows = vmg_change("fits/releases/nacra17-demo/1.0.0", "fits/nacra17-demo", "vpp/boats/nacra17.toml",
                      tws_kts=[6, 9, 12, 15])

Both packs are sailed by the same boat file with the same solver settings and
Sobol seed, so the difference is the packs' alone.
"""

from __future__ import annotations

from pathlib import Path

from .boat import Boat, load_boat
from .models import models_from_pack
from .polar import polar
from .solve import KNOT_MPS


def _pack(p):
    if isinstance(p, (str, Path)):
        from coefpack import load_pack

        return load_pack(p)
    return p


def vmg_change(pack_a, pack_b, boat, tws_kts, *, executor=None, workers=None, starts=None,
               seed=None, bands: bool = False) -> list[dict]:
    """Optimal VMG upwind and downwind per TWS for two packs, and the change B - A.

    Parameters
    ----------
    pack_a, pack_b : Pack or path
        Loaded packs (``coefpack.load_pack``) or their paths; A is the reference.
    boat : Boat or path
        The boat file sailing both.
    tws_kts : sequence of float
        True wind speeds, kts.
    executor, workers, starts, seed : optional
        As for :func:`coefpack.vpp.polar.run_conditions`.
    bands : bool
        Also the linearized standard deviation of each optimal VMG from its
        pack's covariances (:func:`coefpack.vpp.bands.polar_bands`, objective
        only) and the verdict :func:`band_verdict`.

    Returns
    -------
    list of dict
        One row per TWS and direction (``"upwind"``, ``"downwind"``), in
        that order: ``tws_kts, direction, vmg_a_kts, vmg_b_kts, change_kts,
        change_pct`` (VMG as a positive speed towards or away from the wind),
        the optimal ``twa_a_deg, twa_b_deg`` and boat speeds ``u_a_kts,
        u_b_kts``, ``flying_a, flying_b``, ``feasible_a, feasible_b`` and
        ``limited_a, limited_b`` (the model validity bound at the optimum, or
        ""). With an infeasible side the VMG and change are ``None``. With
        ``bands``: ``vmg_a_std_kts, vmg_b_std_kts, band_sd_kts`` and
        ``outside_bands`` (None where a side has no band).

    Raises
    ------
    ModelNeededError, BoatFileError, RangeError
        A pack lacking a model the VPP needs, a bad boat file, or a TWS either
        pack cannot serve.
    """
    boat = boat if isinstance(boat, Boat) else load_boat(boat)
    tws = [float(t) for t in tws_kts]
    runs = [_vmg_optima(p, boat, tws, bands=bands, executor=executor, workers=workers, starts=starts, seed=seed)
            for p in (pack_a, pack_b)]
    return [_change(t, direction, label, runs[0][(t, direction)], runs[1][(t, direction)], bands=bands)
            for t in tws for direction, label in ((1, "upwind"), (-1, "downwind"))]


def _vmg_optima(pack, boat, tws, *, bands: bool, executor, workers, starts, seed) -> dict:
    """``{(tws_kts, direction): record}`` of the VMG optima of one pack (with their bands)."""
    pack = _pack(pack)
    recs = polar(models_from_pack(pack, boat), boat, tws, (), vmg=True, executor=executor, workers=workers,
                 starts=starts, seed=seed)
    if bands:
        from .bands import polar_bands

        recs = polar_bands(pack, boat, recs, samples=0, objective_only=True, executor=executor, workers=workers)
    return {(r["tws_kts"], r["direction"]): r for r in recs}


def _change(t: float, direction: int, label: str, a: dict, b: dict, *, bands: bool) -> dict:
    """One row of :func:`vmg_change`: the optima ``a`` and ``b`` of one TWS and direction."""
    va = direction * a["vmg_mps"] / KNOT_MPS if a["feasible"] else None
    vb = direction * b["vmg_mps"] / KNOT_MPS if b["feasible"] else None
    change = vb - va if va is not None and vb is not None else None
    row = {
        "tws_kts": t, "direction": label, "vmg_a_kts": va, "vmg_b_kts": vb, "change_kts": change,
        "change_pct": 100.0 * change / va if change is not None and va else None,
        "twa_a_deg": a["twa_deg"], "twa_b_deg": b["twa_deg"], "u_a_kts": a["u_kts"], "u_b_kts": b["u_kts"],
        "flying_a": a["flying"], "flying_b": b["flying"], "feasible_a": a["feasible"],
        "feasible_b": b["feasible"], "limited_a": a["limited_by"], "limited_b": b["limited_by"],
    }
    if bands:
        row.update(band_verdict(change, a.get("vmg_kts_std"), b.get("vmg_kts_std")))
    return row


#: Two-sided 95 % normal quantile: a change beyond it is "outside the bands".
Z95 = 1.959963984540054


def band_verdict(change_kts, std_a_kts, std_b_kts) -> dict:
    """Whether a VMG change lies outside the 95 % band of the difference of two packs' optima.

    The two fits are taken as independent, ``SD(B - A) = sqrt(SD_A^2 + SD_B^2)``.
    When B refits A's data plus new runs their errors are positively correlated
    and the true SD of the difference is smaller: the verdict "outside" is
    then conservative (a change called outside is outside), "within" may miss.
    """
    ok = [v is not None and v == v for v in (change_kts, std_a_kts, std_b_kts)]
    if not all(ok):
        return {"vmg_a_std_kts": std_a_kts if ok[1] else None, "vmg_b_std_kts": std_b_kts if ok[2] else None,
                "band_sd_kts": None, "outside_bands": None}
    sd = (std_a_kts ** 2 + std_b_kts ** 2) ** 0.5
    return {"vmg_a_std_kts": std_a_kts, "vmg_b_std_kts": std_b_kts, "band_sd_kts": sd,
            "outside_bands": bool(abs(change_kts) > Z95 * sd)}
