"""The boat file: everything the VPP needs that is not in a coefficient pack.

A boat file is TOML (read with :mod:`tomllib`), documented in ``docs/vpp.md``
and by ``vpp/boats/nacra17.toml``. Unknown sections or keys, wrong types and
bounds with lower above upper are :class:`~coefpack.vpp.errors.BoatFileError`
naming the file and the key (``bounds.heel_deg`` ...).

Axes (those of the raw-data contract): body axes x forward along the
centreline, y to port, z up; the body origin ``O`` is on the centreline at
keel-line height (the height of the foil origins), so at ``fly = 0`` it lies in
the water plane. Lateral positions of paired items (daggerboards, rudders,
hull) are given as magnitudes ``|y|``; the VPP places the leeward and the
windward one on either side.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from .errors import BoatFileError

#: Free variables of the reduced eq. 24, in the optimizer's order. ``twa_deg``
#: joins them for VMG optimization (eq. 25).
VARIABLES = (
    "u_mps",                  # boat speed through the water
    "leeway_deg",             # LW: course to leeward of the heading by this angle
    "heel_deg",               # phi: positive to leeward, negative to windward
    "fly_m",                  # height of the body origin O above the water plane
    "flat",                   # sail depowering factor, eq. 11-13
    "twist_deg",              # sail twist added to the tunnel trim, eq. 9-10, 15-16
    "rudder_angle_deg",       # RA: added to the rudders' leeway (weather helm >= 0)
    "pitch_board_lee_deg",    # leeward daggerboard rake
    "pitch_board_wind_deg",   # windward daggerboard rake
    "pitch_rudder_lee_deg",   # leeward rudder rake
    "pitch_rudder_wind_deg",  # windward rudder rake
    "crew_x_m",               # longitudinal crew position (l_crew of eq. 24)
)

_NUM = (int, float)


def _spec():
    """Section -> key -> (kind, required, default). kind: 'num', 'pos', 'str', 'vec2', 'vec3', 'int', 'bool'."""
    return {
        "boat": {"name": ("str", True, None), "description": ("str", False, "")},
        "environment": {
            "rho_air_kgm3": ("pos", False, 1.25),
            "rho_water_kgm3": ("pos", False, 1000.0),
            "g_mps2": ("pos", False, 9.81),
        },
        "wind": {
            "reference_height_m": ("pos", False, 10.0),
            "roughness_length_m": ("pos", False, 2.0e-4),
            "sail_height_m": ("pos", False, None),
        },
        "rig": {
            "origin_m": ("vec3", False, [0.0, 0.0, 0.0]),
            "reference_area_m2": ("pos", False, None),
            "geometric_span_m": ("pos", False, None),
        },
        "mass": {
            "light_ship_kg": ("pos", True, None),
            "crew_kg": ("pos", True, None),
            "light_ship_x_m": ("num", False, 0.0),
            "cg_z_m": ("num", True, None),
            "crew_arm_m": ("pos", True, None),
            "max_righting_moment_nm": ("pos", False, None),
        },
        "hull": {
            "x_m": ("num", False, 0.0),
            "y_m": ("num", True, None),
            "reference_volume_m3": ("pos", True, None),
            "reference_draft_m": ("pos", True, None),
            "draft_exponent": ("pos", False, 2.0),
        },
        "vmg": {
            "upwind_twa_deg": ("vec2", False, [30.0, 80.0]),
            "downwind_twa_deg": ("vec2", False, [100.0, 175.0]),
            "upwind_sail_set": ("str", False, "upwind"),
            "downwind_sail_set": ("str", False, "downwind"),
        },
        "solver": {
            "method": ("str", False, "SLSQP"),
            "starts": ("int", False, 8),
            "seed": ("int", False, 17),
            "maxiter": ("int", False, 300),
            "tolerance": ("pos", False, 1.0e-4),
        },
    }


_FOIL_KEYS = {"model": ("str", True, None), "origin_m": ("vec3", True, None),
              "force_point_m": ("vec3", False, None)}
_SAIL_KEYS = {"twa_deg": ("vec2", False, [0.0, 180.0])}
_SOLVER_METHODS = ("SLSQP", "trust-constr")


@dataclass(frozen=True)
class Foil:
    """One pair of foils (leeward and windward): the pack model and where it sits."""

    role: str                  # "daggerboard" or "rudder"
    model: str                 # name of the pack's foil model
    origin_m: tuple            # (x, |y|, z) of the foil origin (its fly height is measured there)
    force_point_m: tuple       # (x, |y|, z) where its forces act


@dataclass(frozen=True)
class Boat:
    """A parsed, validated boat file. Lengths m, masses kg, angles deg."""

    name: str
    path: str
    rho_air_kgm3: float
    rho_water_kgm3: float
    g_mps2: float
    wind_reference_height_m: float
    roughness_length_m: float
    sail_height_m: float | None
    rig_origin_m: tuple
    reference_area_m2: float | None
    geometric_span_m: float | None
    light_ship_kg: float
    crew_kg: float
    light_ship_x_m: float
    cg_z_m: float
    crew_arm_m: float
    max_righting_moment_nm: float | None
    hull_x_m: float
    hull_y_m: float
    hull_reference_volume_m3: float
    hull_reference_draft_m: float
    hull_draft_exponent: float
    daggerboard: Foil
    rudder: Foil
    sails: dict                # sail set -> (twa_lo, twa_hi)
    vmg_upwind_twa_deg: tuple
    vmg_downwind_twa_deg: tuple
    vmg_upwind_sail_set: str
    vmg_downwind_sail_set: str
    bounds: dict               # variable -> (lo, hi)
    solver_method: str
    solver_starts: int
    solver_seed: int
    solver_maxiter: int
    tolerance: float
    description: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def mass_kg(self) -> float:
        return self.light_ship_kg + self.crew_kg

    def with_changes(self, **changes) -> "Boat":
        """A copy with some fields replaced (e.g. ``bounds``, ``crew_kg``)."""
        from dataclasses import replace
        return replace(self, **changes)

    def with_bounds(self, **bounds) -> "Boat":
        """A copy with some variable bounds replaced: ``boat.with_bounds(heel_deg=(0, 0))``."""
        new = dict(self.bounds)
        for k, v in bounds.items():
            if k not in VARIABLES:
                raise KeyError(f"unknown free variable {k!r}")
            lo, hi = float(v[0]), float(v[1])
            if lo > hi:
                raise ValueError(f"{k}: lower bound {lo:g} above upper bound {hi:g}")
            new[k] = (lo, hi)
        return self.with_changes(bounds=new)


def _check_value(path, key, kind, value):
    def bad(what):
        raise BoatFileError(path, key, f"expected {what}, got {value!r}")

    if kind in ("num", "pos"):
        if isinstance(value, bool) or not isinstance(value, _NUM) or not math.isfinite(value):
            bad("a finite number")
        if kind == "pos" and value <= 0:
            bad("a positive number")
        return float(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            bad("a positive integer")
        return int(value)
    if kind == "str":
        if not isinstance(value, str) or not value:
            bad("a non-empty string")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            bad("true or false")
        return value
    n = {"vec2": 2, "vec3": 3}[kind]
    if (not isinstance(value, list) or len(value) != n
            or any(isinstance(v, bool) or not isinstance(v, _NUM) or not math.isfinite(v) for v in value)):
        bad(f"a list of {n} finite numbers")
    vals = [float(v) for v in value]
    if kind == "vec2" and vals[0] > vals[1]:
        raise BoatFileError(path, key, f"lower bound {vals[0]:g} is above upper bound {vals[1]:g}")
    return vals


def _section(path, name, table, spec):
    if not isinstance(table, dict):
        raise BoatFileError(path, name, "expected a table")
    for k in table:
        if k not in spec:
            raise BoatFileError(path, f"{name}.{k}",
                                f"unknown key (known in [{name}]: {', '.join(sorted(spec))})")
    out = {}
    for k, (kind, required, default) in spec.items():
        if k in table:
            out[k] = _check_value(path, f"{name}.{k}", kind, table[k])
        elif required:
            raise BoatFileError(path, f"{name}.{k}", "missing required key")
        else:
            out[k] = default
    return out


def parse_boat(doc: Mapping[str, Any], path: str = "<boat>") -> Boat:
    """Validate a parsed boat document (the dict of a TOML file)."""
    spec = _spec()
    known = set(spec) | {"foils", "sails", "bounds"}
    for k in doc:
        if k not in known:
            raise BoatFileError(path, k, f"unknown section (known: {', '.join(sorted(known))})")
    sec = {name: _section(path, name, doc.get(name, {}), s) for name, s in spec.items()}
    if "boat" not in doc:
        raise BoatFileError(path, "boat", "missing required section")
    for name in ("mass", "hull"):
        if name not in doc:
            raise BoatFileError(path, name, "missing required section")

    foils_doc = doc.get("foils", {})
    if not isinstance(foils_doc, dict):
        raise BoatFileError(path, "foils", "expected a table with [foils.daggerboard] and [foils.rudder]")
    for k in foils_doc:
        if k not in ("daggerboard", "rudder"):
            raise BoatFileError(path, f"foils.{k}", "unknown foil (known: daggerboard, rudder)")
    foils = {}
    for role in ("daggerboard", "rudder"):
        if role not in foils_doc:
            raise BoatFileError(path, f"foils.{role}", "missing required section")
        f = _section(path, f"foils.{role}", foils_doc[role], _FOIL_KEYS)
        fp = f["force_point_m"] if f["force_point_m"] is not None else f["origin_m"]
        foils[role] = Foil(role, f["model"], tuple(f["origin_m"]), tuple(fp))

    sails_doc = doc.get("sails", {"upwind": {}})
    if not isinstance(sails_doc, dict) or not sails_doc:
        raise BoatFileError(path, "sails", "expected at least one [sails.<sail set>] table")
    sails = {}
    for name in sorted(sails_doc):
        s = _section(path, f"sails.{name}", sails_doc[name], _SAIL_KEYS)
        sails[name] = tuple(s["twa_deg"])

    bounds_doc = doc.get("bounds")
    if not isinstance(bounds_doc, dict):
        raise BoatFileError(path, "bounds", "missing required section (the bounds of every free variable)")
    bspec = {v: ("vec2", True, None) for v in VARIABLES}
    b = _section(path, "bounds", bounds_doc, bspec)
    bounds = {k: tuple(v) for k, v in b.items()}
    if bounds["u_mps"][0] <= 0:
        raise BoatFileError(path, "bounds.u_mps", "the lower speed bound must be positive")
    if bounds["flat"][0] < 0 or bounds["flat"][1] > 1:
        raise BoatFileError(path, "bounds.flat", "flat lies in [0, 1]")
    if bounds["leeway_deg"][0] < 0:
        raise BoatFileError(path, "bounds.leeway_deg", "leeway is measured to leeward and is >= 0")

    m, h, w, r, e, v, so = (sec[k] for k in ("mass", "hull", "wind", "rig", "environment", "vmg", "solver"))
    if so["method"] not in _SOLVER_METHODS:
        raise BoatFileError(path, "solver.method", f"one of {', '.join(_SOLVER_METHODS)}")
    for key in ("upwind_twa_deg", "downwind_twa_deg"):
        lo, hi = v[key]
        if lo <= 0 or hi >= 180:
            raise BoatFileError(path, f"vmg.{key}", "true wind angles lie strictly between 0 and 180 deg")
    return Boat(
        name=sec["boat"]["name"], path=str(path), description=sec["boat"]["description"],
        rho_air_kgm3=e["rho_air_kgm3"], rho_water_kgm3=e["rho_water_kgm3"], g_mps2=e["g_mps2"],
        wind_reference_height_m=w["reference_height_m"], roughness_length_m=w["roughness_length_m"],
        sail_height_m=w["sail_height_m"],
        rig_origin_m=tuple(r["origin_m"]), reference_area_m2=r["reference_area_m2"],
        geometric_span_m=r["geometric_span_m"],
        light_ship_kg=m["light_ship_kg"], crew_kg=m["crew_kg"], light_ship_x_m=m["light_ship_x_m"],
        cg_z_m=m["cg_z_m"], crew_arm_m=m["crew_arm_m"], max_righting_moment_nm=m["max_righting_moment_nm"],
        hull_x_m=h["x_m"], hull_y_m=abs(h["y_m"]), hull_reference_volume_m3=h["reference_volume_m3"],
        hull_reference_draft_m=h["reference_draft_m"], hull_draft_exponent=h["draft_exponent"],
        daggerboard=foils["daggerboard"], rudder=foils["rudder"], sails=sails,
        vmg_upwind_twa_deg=tuple(v["upwind_twa_deg"]), vmg_downwind_twa_deg=tuple(v["downwind_twa_deg"]),
        vmg_upwind_sail_set=v["upwind_sail_set"], vmg_downwind_sail_set=v["downwind_sail_set"],
        bounds=bounds, solver_method=so["method"], solver_starts=so["starts"], solver_seed=so["seed"],
        solver_maxiter=so["maxiter"], tolerance=so["tolerance"],
    )


def load_boat(path) -> Boat:
    """Read and validate a boat file (TOML)."""
    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as exc:
        raise BoatFileError(p, None, f"cannot read: {exc.strerror or exc}") from None
    try:
        doc = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise BoatFileError(p, None, f"not valid TOML: {exc}") from None
    return parse_boat(doc, str(p))


def default_boat_path() -> Path:
    """The Nacra 17 demo boat file shipped with the VPP."""
    return Path(__file__).with_name("boats") / "nacra17.toml"
