"""The QA document parts of the twist stage: the lattice, the spanwise loading and the per-twist rows.

What the report draws of the vortex-lattice sweep of :mod:`coefpack.pipeline.stages.twist`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from coefpack.pipeline.stages.twist import TwistPoint

NODE_DECIMALS = 4           # lattice nodes in the QA doc to 0.1 mm


def wake_directions(awa_deg: float):
    """Flow and lift directions of the contract for an onset angle (deg)."""
    a = np.radians(awa_deg)
    return np.array([-np.cos(a), np.sin(a), 0.0]), np.array([np.sin(a), np.cos(a), 0.0])


def floats(a, decimals: int | None = None) -> list:
    a = np.asarray(a, dtype=float)
    if decimals is not None:
        a = np.round(a, decimals) + 0.0  # + 0.0: no "-0.0" in the document
    return a.tolist()


def lattice_summary(points: list[TwistPoint], sections) -> dict:
    """Surfaces, panel counts and the lattice nodes at the two ends of the range (to draw it)."""
    lat = points[0].case.solver.lattice
    areas = lat.surface_area_m2()
    surfaces = [{"name": name, "sections": int(len(s.chord_m)), "panels": int(lat.n_chord * lat.n_span),
                 "area_m2": float(areas[i]), "z_foot_m": float(s.le_m[0, 2]), "z_head_m": float(s.le_m[-1, 2])}
                for i, (name, s) in enumerate(zip(lat.names, sections.surfaces))]

    def nodes(point: TwistPoint) -> dict:
        c = point.case
        d, _ = wake_directions(c.result.awa_deg)
        return {"twist_deg": point.twist_deg,
                "grid_m": {name: floats(g, NODE_DECIMALS) for name, g in zip(c.solver.lattice.names,
                                                                              c.solver.lattice.grid_m)},
                "wake_direction": floats(d)}

    return {
        "surfaces": surfaces, "n_chord": int(lat.n_chord), "n_span": int(lat.n_span),
        "n_panels": int(lat.n_panels), "spacing": "cosine chordwise and spanwise (Katz & Plotkin vortex rings)",
        "nodes": [nodes(points[0]), nodes(points[-1])],
        "nodes_layout": "grid_m[surface] is (n_chord + 1) x (n_span + 1) x 3 panel corners in m, boat "
                        "axes, chordwise row first (leading edge row 0), foot to head; the trailing legs "
                        "run from the last row along wake_direction; the image is mirrored in z = mirror_z_m",
    }


def loading(point: TwistPoint) -> dict:
    """Spanwise loading of one case: per surface, strip heights and ``c cl`` (m) and ``cl``."""
    out = {"twist_deg": point.twist_deg, "awa_deg": float(point.case.result.awa_deg), "surfaces": {}}
    for name, d in point.case.result.loading.items():
        out["surfaces"][name] = {"z_m": floats(d["z_m"], 6), "cl_c_m": floats(d["cl_c_m"], 8),
                                 "cl_local": floats(d["cl_local"], 8)}
    return out


def point_row(point: TwistPoint, geometric_span_m: float) -> dict:
    r = point.case.result
    return {"twist_deg": point.twist_deg, "awa_deg": float(r.awa_deg), "cl": float(r.cl),
            "cdi": float(r.cdi), "cdi_nearfield": float(r.cdi_nearfield), "z_ce_m": float(r.z_ce_m),
            "vce": float(r.z_ce_m / geometric_span_m), "span_efficiency": float(r.span_efficiency),
            "effective_span_m": float(r.effective_span_m),
            "lift_share": {k: float(v) for k, v in sorted(r.lift_share.items())},
            "factorizations": int(point.case.factorizations)}


def onset_summary(onset, point: "TwistPoint", rho_kgm3: float) -> dict:
    """The onset of the rates: uniform, or ``[sailplan.onset]`` with the twist and shear it makes over the rig.

    ``awa_twist_deg`` is AWA at the top of the lattice minus AWA at its lowest
    trailing-edge node, ``aws_ratio`` their speed ratio (at zero added twist).
    """
    if onset is None:
        return {"kind": "uniform (no gradient: the rates are increments on the twisted-flow tunnel data)",
                "rho_kgm3": float(rho_kgm3), "aws_mps": 1.0}
    from dataclasses import asdict

    from coefpack.panel.onset import onset_twist_deg

    lat, flow = point.case.solver.lattice, point.case.flow
    z_low, z_top = float(lat.te_m[:, 2].min()), float(max(g[..., 2].max() for g in lat.grid_m))
    twist, ratio = onset_twist_deg(flow, z_low_m=z_low, z_high_m=z_top)
    return {"kind": f"twisted: {onset.profile}-law true wind gradient and the apparent wind of the boat speed "
                    "(seed 000 eq. 14); the trim turns the whole profile", **asdict(onset),
            "rho_kgm3": float(rho_kgm3), "z_low_m": z_low, "z_top_m": z_top, "awa_twist_deg": twist,
            "aws_ratio": ratio}
