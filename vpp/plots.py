"""Figures of a VPP run (matplotlib, Agg backend), after seed 000 Figs. 17, 18, 20 and 21.

* :func:`plot_polar` -- boat speed over TWA per TWS (Fig. 17), flying points filled,
  VMG targets as stars;
* :func:`plot_trim_twa` -- flat, twist, heel, crew position and rudder angle over
  TWA per TWS;
* :func:`plot_vmg` -- VMG-optimal boat speed, TWA and fly height over TWS (Fig. 18);
* :func:`plot_trim` -- daggerboard and rudder pitch, heel, flat and twist of the
  VMG optima over TWS (Figs. 20-21).

Infeasible points are left out (they have no equilibrium); points limited by
a model's validity range are drawn hollow. PNGs carry no timestamp or
software version, so the same records give the same bytes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

_PNG_META = {"Software": None}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=110, metadata=_PNG_META)
    _pyplot().close(fig)  # clf() alone leaves the figure registered with pyplot: a polar run leaked one per plot
    return path


def _band(ax, x, y, std, color) -> None:
    """Shade ``y -+ 2 std`` (the 95 % band of docs/uncertainty.md) where the records carry a band."""
    sd = np.array([np.nan if v is None else v for v in std], float)
    if np.isfinite(sd).any():
        y = np.asarray(y, float)
        ax.fill_between(x, y - 2.0 * sd, y + 2.0 * sd, color=color, alpha=0.2, lw=0)


#: The polar's marker key: (marker, face colour, label) of each kind of point.
POLAR_KEY = (("o", None, "flying"), ("s", "white", "hull in water"), ("x", None, "at a model's validity bound"),
             ("*", None, "VMG target"))


def plot_polar(records, path, title: str = "", vmg_records=()) -> Path:
    """Polar diagram: boat speed (kts) against TWA per TWS (seed 000 Fig. 17); returns the file written.

    The marker key (flying / hull in water / at a validity bound, and the VMG
    targets of ``vmg_records``, drawn as stars) is kept under a custom ``title``.
    """
    plt = _pyplot()
    pts = [r for r in records if r["objective"] == "speed" and r["feasible"]]
    targets = [r for r in vmg_records if r["objective"] == "vmg" and r["feasible"]]
    fig = plt.figure(figsize=(7.0, 7.0))
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    ax.set_thetamin(0)
    ax.set_thetamax(180)
    tws_all = sorted({r["tws_kts"] for r in pts + targets})
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(tws_all), 1)))
    for c, tws in zip(colors, tws_all):
        rs = sorted((r for r in pts if r["tws_kts"] == tws), key=lambda r: r["twa_deg"])
        th = np.radians([r["twa_deg"] for r in rs])
        u = np.array([r["u_kts"] for r in rs])
        ax.plot(th, u, "-", color=c, label=f"{tws:g} kts")
        _band(ax, th, u, [r.get("u_kts_std") for r in rs], c)
        fly = np.array([r["flying"] for r in rs], bool)
        lim = np.array([bool(r["limited_by"]) for r in rs], bool)
        ax.plot(th[fly & ~lim], u[fly & ~lim], "o", color=c, ms=5)
        ax.plot(th[~fly & ~lim], u[~fly & ~lim], "s", color=c, ms=4, mfc="white")
        ax.plot(th[lim], u[lim], "x", color=c, ms=5)
        for r in (t for t in targets if t["tws_kts"] == tws):
            ax.plot(np.radians(r["twa_deg"]), r["u_kts"], "*", color=c, ms=11, mec="black", mew=0.5)
    ax.set_xlabel("TWA (deg); boat speed (kts) radial")
    key = "; ".join(f"{m} {label}" for m, _, label in POLAR_KEY[: 4 if targets else 3])
    if any(r.get("u_kts_std") == r.get("u_kts_std") and "u_kts_std" in r for r in pts):
        key += "; shaded: +-2 SD of boat speed (95 % band)"
    ax.set_title((f"{title}\n" if title else "Velocity polar\n") + key, fontsize=9)
    if ax.get_legend_handles_labels()[0]:  # nothing feasible: nothing to label
        ax.legend(loc="lower left", bbox_to_anchor=(0.85, 0.0), fontsize=8, title="TWS")
    return _save(fig, Path(path))


#: Trim variables of :func:`plot_trim_twa`: (record key, axis label).
TRIM_VARIABLES = (("flat", "flat"), ("twist_deg", "twist (deg)"), ("heel_deg", "heel (deg, > 0 leeward)"),
                  ("crew_y_m", "crew y (m, + windward)"), ("rudder_angle_deg", "rudder angle (deg)"))


def plot_trim_twa(records, path, title: str = "") -> Path:
    """The trim variables (flat, twist, heel, crew position, rudder angle) against TWA, one line per TWS."""
    plt = _pyplot()
    pts = [r for r in records if r["objective"] == "speed" and r["feasible"]]
    fig, axes = plt.subplots(len(TRIM_VARIABLES), 1, figsize=(7.0, 10.0), sharex=True)
    tws_all = sorted({r["tws_kts"] for r in pts})
    colors = plt.cm.viridis(np.linspace(0, 0.9, max(len(tws_all), 1)))
    for c, tws in zip(colors, tws_all):
        rs = sorted((r for r in pts if r["tws_kts"] == tws), key=lambda r: r["twa_deg"])
        for ax, (key, _) in zip(axes, TRIM_VARIABLES):
            ax.plot([r["twa_deg"] for r in rs], [r[key] for r in rs], "-o", color=c, ms=3, label=f"{tws:g} kts")
    for ax, (_, label) in zip(axes, TRIM_VARIABLES):
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("TWA (deg)")
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(fontsize=7, ncol=4, title="TWS")
    axes[0].set_title(title or "Trim against TWA", fontsize=9)
    fig.tight_layout()
    return _save(fig, Path(path))


def _vmg_series(records, direction):
    rs = sorted((r for r in records if r["objective"] == "vmg" and r["direction"] == direction and r["feasible"]),
                key=lambda r: r["tws_kts"])
    return rs, np.array([r["tws_kts"] for r in rs])


def plot_vmg(records, path, title: str = "") -> Path:
    """VMG-optimal boat speed, VMG, TWA and fly height over TWS, upwind and downwind."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 8.0), sharex=True)
    for direction, style, label in ((1, "-o", "upwind"), (-1, "--s", "downwind")):
        rs, tws = _vmg_series(records, direction)
        if not rs:
            continue
        line, = axes[0].plot(tws, [r["u_kts"] for r in rs], style, label=f"boat speed, {label}")
        _band(axes[0], tws, [r["u_kts"] for r in rs], [r.get("u_kts_std") for r in rs], line.get_color())
        line, = axes[0].plot(tws, [abs(r["vmg_kts"]) for r in rs], style, alpha=0.5, label=f"|VMG|, {label}")
        _band(axes[0], tws, [abs(r["vmg_kts"]) for r in rs], [r.get("vmg_kts_std") for r in rs], line.get_color())
        axes[1].plot(tws, [r["twa_deg"] for r in rs], style, label=label)
        axes[2].plot(tws, [1000.0 * r["fly_m"] for r in rs], style, label=label)
    axes[0].set_ylabel("kts")
    axes[1].set_ylabel("optimal TWA (deg)")
    axes[2].set_ylabel("fly height of O (mm)")
    axes[2].axhline(0.0, color="0.6", lw=0.8)
    axes[2].set_xlabel("TWS (kts)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title(title or "VMG optima (fly < 0: hull in the water)", fontsize=9)
    fig.tight_layout()
    return _save(fig, Path(path))


def plot_trim(records, path, title: str = "") -> Path:
    """Foil pitches, heel, flat and twist of the VMG optima over TWS (upwind solid, downwind dashed)."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 8.0), sharex=True)
    for direction, ls in ((1, "-"), (-1, "--")):
        rs, tws = _vmg_series(records, direction)
        if not rs:
            continue
        tag = "up" if direction > 0 else "down"
        for key, lab in (("pitch_board_lee_deg", "board lee"), ("pitch_board_wind_deg", "board wind"),
                         ("pitch_rudder_lee_deg", "rudder lee"), ("pitch_rudder_wind_deg", "rudder wind")):
            axes[0].plot(tws, [r[key] for r in rs], ls, marker=".", label=f"{lab}, {tag}")
        axes[1].plot(tws, [r["heel_deg"] for r in rs], ls, marker=".", label=f"heel, {tag}")
        axes[1].plot(tws, [r["twist_deg"] for r in rs], ls, marker=".",
                     label=f"twist, {tag}" + (" (fixed: no rates)" if any(r["twist_fixed"] for r in rs) else ""))
        axes[2].plot(tws, [r["flat"] for r in rs], ls, marker=".", label=f"flat, {tag}")
        axes[1].plot(tws, [r["rudder_angle_deg"] for r in rs], ls, marker="+", label=f"rudder angle, {tag}")
        axes[2].plot(tws, [r["heeling_moment_nm"] / r["righting_moment_max_nm"] for r in rs], ls, marker="x",
                     label=f"flow heeling moment / crew at full trapeze, {tag}")
    axes[0].set_ylabel("pitch (deg)")
    axes[1].set_ylabel("deg (heel > 0 to leeward)")
    axes[2].set_ylabel("fraction")
    axes[2].set_xlabel("TWS (kts)")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, ncol=2)
    axes[0].set_title(title or "Trim at the VMG optima", fontsize=9)
    fig.tight_layout()
    return _save(fig, Path(path))
