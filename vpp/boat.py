"""The boat file: everything the VPP needs that is not in a coefficient pack.

A boat file is TOML (read with :mod:`tomllib`), documented in ``docs/vpp.md``
and by ``vpp/boats/nacra17.toml``, and validated by the JSON Schema
``vpp/boats/boat.schema.json`` (which also holds the defaults). Unknown
sections or keys, wrong types, values outside their range, NaN or infinity and
bounds with lower above upper are :class:`~coefpack.vpp.errors.BoatFileError`
naming the file, the line and the key (``bounds.heel_deg`` ...).

Axes (those of the raw-data contract): body axes x forward along the
centreline, y to port, z up; the body origin ``O`` is on the centreline at
keel-line height (the height of the foil origins), so at ``fly = 0`` it lies in
the water plane. Lateral positions of paired items (daggerboards, rudders,
hull) are given as magnitudes ``|y|``; the VPP places the leeward and the
windward one on either side.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import jsonschema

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
    "rudder_angle_deg",       # RA: added to the rudders' leeway; balances yaw (> 0 weather helm)
    "pitch_board_lee_deg",    # leeward daggerboard rake
    "pitch_board_wind_deg",   # windward daggerboard rake
    "pitch_rudder_lee_deg",   # leeward rudder rake
    "pitch_rudder_wind_deg",  # windward rudder rake
    "crew_x_m",               # longitudinal crew position (l_crew of eq. 24)
    "crew_y_m",               # lateral crew position, + to windward of the centreline (roll balance)
)
#: Free variable that joins the others for VMG optimization (eq. 25).
TWA = "twa_deg"
#: The variables of a state, in the row order of ``Problem.state_matrix`` (vpp/solve.py).
STATE_NAMES = (TWA,) + VARIABLES


def state_dict(matrix) -> dict:
    """``{name: row}`` of a state matrix (``(len(STATE_NAMES), k)``; the rows are views)."""
    return dict(zip(STATE_NAMES, matrix))


#: Equilibrium residuals imposed (eq. 22 with the roll balance); ``res_mz_nm`` joins them with yaw balance.
RESIDUALS = ("res_fx_n", "res_fy_n", "res_fz_n", "res_mx_nm", "res_my_nm", "res_mz_nm")

_SCHEMA_FILE = "boat.schema.json"


@lru_cache(maxsize=1)
def schema() -> dict:
    """The boat file's JSON Schema (``vpp/boats/boat.schema.json``), defaults included."""
    return json.loads(resources.files("coefpack.vpp").joinpath("boats", _SCHEMA_FILE).read_text())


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
    yaw_balance: bool          # False: seed 000's variant without sum Mz = 0 (sec. 8)
    bounds: dict               # variable -> (lo, hi)
    solver_method: str
    solver_starts: int
    solver_seed: int
    solver_maxiter: int
    tolerance: float
    description: str = ""
    solver_jacobian: str = "differences"   # or "analytic" (exact; needs models that take Jets)

    @property
    def mass_kg(self) -> float:
        return self.light_ship_kg + self.crew_kg

    @property
    def crew_arm_m(self) -> float:
        """The crew's largest lever to windward (full trapeze): the upper bound of ``crew_y_m``."""
        return self.bounds["crew_y_m"][1]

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


def line_of_key(text: str, keys: tuple) -> int | None:
    """Line (1-based) of the last key of ``keys`` in the TOML text, or of its table header.

    TOML keeps no line numbers after parsing; the key is looked for inside the
    table ``[keys[:-1]]`` (dotted headers such as ``[foils.rudder]`` included).
    """
    keys = tuple(str(k) for k in keys if isinstance(k, str))
    if not keys:
        return None
    table, key = ".".join(keys[:-1]), keys[-1]
    header = re.compile(r"^\s*\[\s*([^\]]+?)\s*\]")
    assign = re.compile(rf"^\s*{re.escape(key)}\s*=")
    current = ""
    for number, line in enumerate(text.splitlines(), start=1):
        m = header.match(line)
        if m:
            current = m.group(1)
            if current == ".".join(keys):
                return number
        elif current == table and assign.match(line):
            return number
    return None


def _schema_error(path, text: str, error: jsonschema.ValidationError) -> BoatFileError:
    """The first schema violation as a :class:`BoatFileError` naming file, line and key."""
    where = [str(p) for p in error.absolute_path if isinstance(p, str)]
    if error.validator == "additionalProperties":
        allowed = sorted(error.schema.get("properties", {}))
        unknown = sorted(set(error.instance) - set(allowed))[0]
        keys = (*where, unknown)
        what = "section" if len(keys) == 1 else "key"
        message = f"unknown {what} (known{' in [' + '.'.join(where) + ']' if where else ''}: {', '.join(allowed)})"
    elif error.validator == "required":
        missing = re.match(r"'([^']+)'", error.message).group(1)
        keys = (*where, missing)
        message = "missing required " + ("section" if len(keys) == 1 else "key")
    else:
        keys = tuple(where)
        message = error.message
    line = line_of_key(text, keys) or line_of_key(text, tuple(where))
    return BoatFileError(path, ".".join(keys) or None, message, line=line)


def _with_defaults(doc: Mapping, sch: Mapping) -> dict:
    """``doc`` with every absent key that has a schema ``default`` filled in (sections too)."""
    out = dict(doc)
    for name, sub in sch.get("properties", {}).items():
        sub = _resolve(sub)
        if sub.get("type") == "object" and "properties" in sub:
            out[name] = _with_defaults(out.get(name, {}), sub)
        elif name not in out and "default" in sub:
            out[name] = sub["default"]
    return out


def _resolve(sub: Mapping) -> Mapping:
    ref = sub.get("$ref")
    if ref is None:
        return sub
    target = schema()
    for part in ref.lstrip("#/").split("/"):
        target = target[part]
    return {**target, **{k: v for k, v in sub.items() if k != "$ref"}}


def _non_finite(doc, keys=()):
    """Keys of the first NaN or infinity in ``doc`` (TOML allows ``nan`` and ``inf``), or None."""
    if isinstance(doc, float) and not math.isfinite(doc):
        return keys
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        found = _non_finite(v, keys + (k,))
        if found is not None:
            return found
    return None


def parse_boat(doc: Mapping[str, Any], path: str = "<boat>", text: str = "") -> Boat:
    """Validate a parsed boat document (the dict of a TOML file) against the schema.

    ``text`` (the TOML source) lets errors name the line of the key.
    """
    errors = sorted(jsonschema.Draft202012Validator(schema()).iter_errors(doc),
                    key=lambda e: (e.validator != "additionalProperties", list(map(str, e.absolute_path))))
    if errors:
        raise _schema_error(path, text, errors[0])
    bad = _non_finite(doc)
    if bad is not None:
        keys = tuple(k for k in bad if isinstance(k, str))
        raise BoatFileError(path, ".".join(keys), "expected a finite number", line=line_of_key(text, keys))
    d = _with_defaults(doc, schema())
    # What a schema cannot say: the two ends of a range in order.
    pairs = [("bounds", k) for k in d["bounds"]] + [("vmg", k) for k in d["vmg"]]
    pairs += [("sails", s, "twa_deg") for s in d.get("sails", {})]
    for keys in pairs:
        value = d[keys[0]][keys[1]] if len(keys) == 2 else d["sails"][keys[1]]["twa_deg"]
        if value[0] > value[1]:
            raise BoatFileError(path, ".".join(keys), f"lower bound {value[0]:g} is above upper bound {value[1]:g}",
                                line=line_of_key(text, keys))
    foils = {}
    for role, f in d["foils"].items():
        foils[role] = Foil(role, f["model"], tuple(map(float, f["origin_m"])),
                           tuple(map(float, f.get("force_point_m", f["origin_m"]))))
    sails = {name: tuple(map(float, s.get("twa_deg", (0.0, 180.0))))
             for name, s in sorted(d.get("sails", {"upwind": {}}).items())}
    m, h, w, r, e, v, so = (d[k] for k in ("mass", "hull", "wind", "rig", "environment", "vmg", "solver"))
    fnum = lambda x: None if x is None else float(x)  # noqa: E731
    return Boat(
        name=d["boat"]["name"], path=str(path), description=d["boat"]["description"],
        rho_air_kgm3=float(e["rho_air_kgm3"]), rho_water_kgm3=float(e["rho_water_kgm3"]), g_mps2=float(e["g_mps2"]),
        wind_reference_height_m=float(w["reference_height_m"]), roughness_length_m=float(w["roughness_length_m"]),
        sail_height_m=fnum(w["sail_height_m"]), rig_origin_m=tuple(map(float, r["origin_m"])),
        reference_area_m2=fnum(r["reference_area_m2"]), geometric_span_m=fnum(r["geometric_span_m"]),
        light_ship_kg=float(m["light_ship_kg"]), crew_kg=float(m["crew_kg"]),
        light_ship_x_m=float(m["light_ship_x_m"]), cg_z_m=float(m["cg_z_m"]),
        hull_x_m=float(h["x_m"]), hull_y_m=float(h["y_m"]), hull_reference_volume_m3=float(h["reference_volume_m3"]),
        hull_reference_draft_m=float(h["reference_draft_m"]), hull_draft_exponent=float(h["draft_exponent"]),
        daggerboard=foils["daggerboard"], rudder=foils["rudder"], sails=sails,
        vmg_upwind_twa_deg=tuple(map(float, v["upwind_twa_deg"])),
        vmg_downwind_twa_deg=tuple(map(float, v["downwind_twa_deg"])),
        yaw_balance=bool(d["equilibrium"]["yaw_balance"]),
        bounds={k: (float(lo), float(hi)) for k, (lo, hi) in d["bounds"].items()},
        solver_method=so["method"], solver_starts=int(so["starts"]), solver_seed=int(so["seed"]),
        solver_maxiter=int(so["maxiter"]), tolerance=float(so["tolerance"]), solver_jacobian=so["jacobian"],
    )


def load_boat(path) -> Boat:
    """Read and validate a boat file (TOML)."""
    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as exc:
        raise BoatFileError(p, None, f"cannot read: {exc.strerror or exc}") from None
    try:
        source = text.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BoatFileError(p, None, "not valid UTF-8", line=text[: exc.start].count(b"\n") + 1) from None
    try:
        doc = tomllib.loads(source)
    except tomllib.TOMLDecodeError as exc:
        at = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
        message = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(exc))
        raise BoatFileError(p, None, f"not valid TOML: {message}" + (f" (column {at.group(2)})" if at else ""),
                            line=int(at.group(1)) if at else None) from None
    return parse_boat(doc, str(p), text=source)


def default_boat_path() -> Path:
    """The Nacra 17 demo boat file shipped with the VPP."""
    return Path(__file__).with_name("boats") / "nacra17.toml"
