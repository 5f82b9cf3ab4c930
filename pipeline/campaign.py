"""Reading and validating ``campaign.toml`` (raw-data contract version 1).

The structure is checked against ``schema/campaign.schema.json`` with
jsonschema (unknown keys are errors: a typo must not be silently ignored);
what a schema cannot say (ranges in order, paths inside the campaign folder,
unique names) is checked here. TOML has no line numbers after parsing, so an
error about a key is located by finding the key's line in the text.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path, PurePosixPath

import jsonschema

from .errors import DataError
from .records import (RIG_KEYS, BoatConfig, CampaignConfig, FoilConfig, HullConfig, OnsetConfig, PanelSweepConfig,
                      SailConfig, SailplanConfig, SailSetConfig, SweepConfig, WindtunnelConfig)

CAMPAIGN_FILE = "campaign.toml"
# The sail stages normalize by the rig (seed 000 eq. 5); the others need only densities.
RIG_SECTIONS = ("windtunnel", "sailplan")
#: Lattices of straight horseshoe legs (the peers'), which the legs along the onset make wrong.
STRAIGHT_LEG_LATTICES = ("horseshoe", "planar")


@lru_cache(maxsize=1)
def _schema() -> dict:
    text = resources.files("coefpack.pipeline").joinpath("schema/campaign.schema.json").read_text()
    return json.loads(text)


def _line_of_key(text: str, path: tuple) -> int | None:
    """Best-effort line of the last named key of ``path`` in the TOML text."""
    keys = [p for p in path if isinstance(p, str)]
    if not keys:
        return None
    pattern = re.compile(rf"^\s*(\[\[?\s*)?{re.escape(keys[-1])}(\s*\]\]?)?\s*(=|$)")
    section = keys[0] if len(keys) > 1 else None
    in_section = section is None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if section is not None and stripped.startswith("["):
            in_section = stripped.strip("[] ") == section
            if in_section and len(keys) == 1:
                return number
            continue
        if in_section and pattern.match(line):
            return number
    return None


def _describe(error: jsonschema.ValidationError) -> tuple[tuple, str]:
    path = tuple(error.absolute_path)
    if error.validator == "additionalProperties":
        allowed = sorted(error.schema.get("properties", {}))
        unknown = sorted(set(error.instance) - set(allowed))
        where = ".".join(str(p) for p in path) or "top level"
        return path + (unknown[0],), (f"unknown key '{unknown[0]}' in [{where}]; "
                                      f"allowed: {', '.join(allowed)}")
    if error.validator == "required":
        where = ".".join(str(p) for p in path) or "top level"
        return path, f"[{where}]: {error.message}"
    key = ".".join(str(p) for p in path)
    return path, f"'{key}': {error.message}"


#: Largest campaign.toml read: the demo's is 3 kB; a megabyte is not a configuration.
MAX_TOML_BYTES = 2**20
#: Largest magnitude of any float in campaign.toml. Its numbers are boat lengths (m),
#: densities (kg/m^3), angles (deg), areas (m^2) and scale factors: none reaches a
#: million in SI, and 1e308 would overflow the first square a fit takes.
MAX_TOML_MAGNITUDE = 1e6


def _bad_floats(doc, path: tuple = ()):
    """``(key path, value)`` of every float in a parsed TOML document that is not finite or too large."""
    if isinstance(doc, dict):
        for key in sorted(doc):
            yield from _bad_floats(doc[key], path + (key,))
    elif isinstance(doc, list):
        for i, item in enumerate(doc):
            yield from _bad_floats(item, path + (i,))
    elif isinstance(doc, float) and not (math.isfinite(doc) and abs(doc) <= MAX_TOML_MAGNITUDE):
        yield path, doc


#: Physical ranges of scalar keys beyond what the schema says, with the reason.
TOML_RANGES = {
    ("windtunnel", "model_scale"): (1.0, 1000.0, "full scale to a 1:1000 model; smaller is no tunnel model, "
                                                 "and its coefficients overflow the span fit's statistics"),
}


def _refuse_out_of_range(doc: dict, text: str, source: str) -> None:
    for path, (lo, hi, why) in TOML_RANGES.items():
        value = doc.get(path[0], {}).get(path[1])
        if isinstance(value, (int, float)) and not lo <= value <= hi:
            raise DataError(source, f"'{'.'.join(path)}' = {value:g} is outside [{lo:g}, {hi:g}] ({why})",
                            line=_line_of_key(text, path))


def _refuse_bad_floats(doc: dict, text: str, source: str) -> None:
    """TOML allows ``nan`` and ``inf`` and JSON Schema's ``number`` accepts them; no campaign does."""
    for path, value in _bad_floats(doc):
        key = ".".join(str(p) for p in path)
        what = (f"{value!r} is not a finite number" if not math.isfinite(value) else
                f"{value:g} is beyond the {MAX_TOML_MAGNITUDE:g} any number of a campaign can be")
        raise DataError(source, f"'{key}' = {what}", line=_line_of_key(text, path))


def safe_relative_path(root: Path, value: str, source: str, key: str, line: int | None) -> Path:
    """Resolve a path named in ``campaign.toml``, refusing anything outside ``root``."""
    if re.search(r"[\x00-\x1f\x7f]", value):
        # A NUL byte cannot reach the OS (Python raises ValueError); no control character names a file.
        raise DataError(source, f"'{key}' = {value!r}: control characters are not allowed in a path", line=line)
    pure = PurePosixPath(value)
    if pure.is_absolute() or "\\" in value or re.match(r"^[A-Za-z]:", value):
        raise DataError(source, f"'{key}' = '{value}': paths must be relative to the campaign folder",
                        line=line)
    if ".." in pure.parts:
        raise DataError(source, f"'{key}' = '{value}': '..' would leave the campaign folder",
                        line=line)
    full = root / pure
    resolved = full.resolve()
    if not resolved.is_relative_to(root.resolve()):
        raise DataError(source, f"'{key}' = '{value}' links outside the campaign folder", line=line)
    if not resolved.is_file():
        raise DataError(source, f"'{key}' = '{value}': no such file in the campaign folder", line=line)
    return full


def _parse(path: Path) -> tuple[dict, str]:
    """The TOML document and its text; size, encoding and syntax errors name the line."""
    source = str(path)
    if not path.is_file():
        raise DataError(source, "no campaign.toml: a campaign folder must hold one")
    if path.stat().st_size > MAX_TOML_BYTES:
        raise DataError(source, f"{path.stat().st_size} bytes; a campaign.toml holds at most {MAX_TOML_BYTES}")
    raw = path.read_bytes()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise DataError(source, "not valid UTF-8", line=line) from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        match = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
        line = int(match.group(1)) if match else None
        message = re.sub(r"\s*\(at line \d+, column \d+\)", "", str(exc))
        if match:
            message += f" (column {match.group(2)})"
        raise DataError(source, f"TOML syntax error: {message}", line=line) from None


def _validate(doc: dict, text: str, source: str) -> None:
    """The schema, then what it cannot say: finite floats and physical ranges."""
    _refuse_bad_floats(doc, text, source)
    validator = jsonschema.Draft202012Validator(_schema())
    # An unknown key is reported before a missing one: a typo causes both, and
    # naming the typo is what helps.
    errors = sorted(validator.iter_errors(doc), key=lambda e: (e.validator != "additionalProperties",
                                                               list(map(str, e.absolute_path)), e.message))
    if errors:
        key_path, message = _describe(errors[0])
        raise DataError(source, message, line=_line_of_key(text, key_path))
    _refuse_out_of_range(doc, text, source)


@dataclass(frozen=True)
class _Reader:
    """What every section parser needs to name a key's line and check paths and ranges."""

    root: Path
    source: str
    text: str

    def line(self, *keys) -> int | None:
        return _line_of_key(self.text, keys)

    def rel(self, value: str, *keys) -> str:
        """A file named in the campaign: relative, inside the folder, existing."""
        safe_relative_path(self.root, value, self.source, ".".join(map(str, keys)), self.line(*keys))
        return str(PurePosixPath(value))

    def ordered(self, pair, *keys) -> tuple[float, float]:
        lo, hi = float(pair[0]), float(pair[1])
        if not lo < hi:
            raise DataError(self.source, f"'{'.'.join(keys)}' = [{lo:g}, {hi:g}]: the lower bound must be "
                            "below the upper", line=self.line(*keys))
        return lo, hi

    def unique(self, names: list[str], section: str) -> None:
        _unique(names, section, self.source, self.text)


def _windtunnel(w: dict, r: _Reader) -> WindtunnelConfig:
    files = tuple(r.rel(f, "windtunnel", "files") for f in w["files"])
    if len(set(files)) != len(files):
        raise DataError(r.source, "'windtunnel.files' names a file twice", line=r.line("windtunnel", "files"))
    sails = tuple(SailConfig(name=v["name"], area_m2=float(v["area_m2"]), z_ce_m=v.get("z_ce_m"),
                             x_ce_m=v.get("x_ce_m")) for v in w.get("sail", []))
    r.unique([v.name for v in sails], "windtunnel.sail")
    return WindtunnelConfig(files=files, model_scale=float(w["model_scale"]),
                            linear_awa_deg=r.ordered(w["linear_awa_deg"], "windtunnel", "linear_awa_deg"),
                            noise_free=bool(w.get("noise_free", False)),
                            effective_span_m=w.get("effective_span_m"), sails=sails,
                            drag_in_table=w.get("drag_in_table", "total"))


def _foils(items: list, r: _Reader) -> tuple:
    foils = tuple(FoilConfig(name=f["name"], file=r.rel(f["file"], "foil", "file")) for f in items)
    r.unique([f.name for f in foils], "foil")
    return foils


def _hull(h: dict, r: _Reader) -> HullConfig:
    return HullConfig(file=r.rel(h["file"], "hull", "file"))


def _sailplan(s: dict, r: _Reader) -> SailplanConfig:
    file = r.rel(s["file"], "sailplan", "file")
    if PurePosixPath(file).suffix.lower() not in (".csv", ".stl", ".obj", ".ply"):
        raise DataError(r.source, f"'sailplan.file' = '{file}': expected a .csv of sections or an "
                        ".stl/.obj/.ply mesh", line=r.line("sailplan", "file"))
    sail_sets = tuple(SailSetConfig(name=v["name"], surfaces=tuple(v["surfaces"]), cl_ref=v.get("cl_ref"))
                      for v in s.get("sail_set", []))
    r.unique([v.name for v in sail_sets], "sailplan.sail_set")
    lattice, wake = s.get("lattice", "ring"), s.get("wake", "onset")
    if lattice in STRAIGHT_LEG_LATTICES and wake == "onset":  # panel/wake.py check_straight_legs, said at load
        raise DataError(r.source, f"[sailplan] lattice = '{lattice}' needs wake = 'body': its straight legs "
                        "along the onset would pass the panels behind far off the sail (docs/panel.md)",
                        line=r.line("sailplan", "lattice"))
    onset = None
    if "onset" in s:
        onset = _onset_config(s["onset"], r.source, r.line("sailplan", "onset") or r.line("sailplan.onset", "profile"))
    return SailplanConfig(file=file, twist_deg=r.ordered(s["twist_deg"], "sailplan", "twist_deg"),
                          mirror_z_m=s.get("mirror_z_m"), sail_sets=sail_sets, wake=wake,
                          forces=s.get("forces", "all"), lattice=lattice, onset=onset)


def _sweeps(items: list, r: _Reader) -> tuple:
    sweeps = []
    for s in items:
        overlap = set(s["inputs"]) & set(s["outputs"])
        if overlap:
            raise DataError(r.source, f"sweep '{s['name']}': {sorted(overlap)} is both an input and an output",
                            line=r.line("sweep", "inputs"))
        sweeps.append(SweepConfig(
            name=s["name"], file=r.rel(s["file"], "sweep", "file"),
            inputs=tuple(s["inputs"]), outputs=tuple(s["outputs"]),
            moment_point_m=tuple(float(v) for v in s.get("moment_point_m", (0.0, 0.0, 0.0))),
            vpp_origin_m=tuple(float(v) for v in s.get("vpp_origin_m", (0.0, 0.0, 0.0))),
            reference_area_m2=s.get("reference_area_m2"),
            reference_length_m=s.get("reference_length_m"),
            model=s.get("model"), groups=tuple(s.get("groups", ())),
            independent=bool(s.get("independent", False))))
    r.unique([s.name for s in sweeps], "sweep")
    return tuple(sweeps)


#: The data sections of campaign.toml, read in this order: TOML key, the
#: ``CampaignConfig`` field it fills, its parser, and the field's value when absent.
SECTIONS = (
    ("windtunnel", "windtunnel", _windtunnel, None),
    ("foil", "foils", _foils, ()),
    ("hull", "hull", _hull, None),
    ("sailplan", "sailplan", _sailplan, None),
    ("sweep", "sweeps", _sweeps, ()),
)


def load_campaign_config(root: Path) -> CampaignConfig:
    """Parse and validate ``root/campaign.toml``.

    Raises
    ------
    DataError
        Naming ``campaign.toml``, the line where it can be found, and the key.
    """
    root = Path(root)
    path = root / CAMPAIGN_FILE
    doc, text = _parse(path)
    _validate(doc, text, str(path))
    r = _Reader(root, str(path), text)
    boat = _boat(doc, r.source, text)
    fields = {name: parse(doc[key], r) if key in doc else empty for key, name, parse, empty in SECTIONS}
    # A panel sweep runs on the sail plan and shares the surface names of the sweeps.
    panel_sweeps = _panel_sweeps(doc, fields["sailplan"], [s.name for s in fields["sweeps"]], r.source, r.line)
    c = doc["campaign"]
    return CampaignConfig(name=c["name"], title=c["title"], synthetic=c["synthetic"], boat=boat,
                          qa=doc.get("qa", {}), panel_sweeps=panel_sweeps, **fields)


def _boat(doc: dict, source: str, text: str) -> BoatConfig:
    """``[boat]``, optional: the rig all or nothing, and required by the sail stages."""
    b = doc.get("boat", {})
    given = [k for k in RIG_KEYS if k in b]
    if given and len(given) != len(RIG_KEYS):
        absent = [k for k in RIG_KEYS if k not in b]
        raise DataError(source, f"[boat] gives {', '.join(given)} but not {', '.join(absent)}: "
                        "the rig is given whole or not at all", line=_line_of_key(text, ("boat",)))
    for section in RIG_SECTIONS:
        if section in doc and not given:
            raise DataError(source, f"[{section}] needs the rig in [boat] ({', '.join(RIG_KEYS)})",
                            line=_line_of_key(text, (section,)))
    densities = {k: b[k] for k in ("rho_air_kgm3", "rho_water_kgm3") if k in b}
    return BoatConfig(**{k: b[k] for k in given}, **densities)


def _unique(names: list[str], section: str, source: str, text: str) -> None:
    headers = [n for n, line in enumerate(text.splitlines(), start=1)
               if re.match(rf"^\s*\[\[\s*{re.escape(section)}\s*\]\]", line)]
    seen = set()
    for i, name in enumerate(names):
        if name in seen:
            raise DataError(source, f"two [[{section}]] sections are named '{name}'",
                            line=headers[i] if i < len(headers) else None)
        seen.add(name)


#: The shape parameter each wind-gradient law of ``[sailplan.onset]`` needs (coefpack.panel.onset.PROFILES).
ONSET_SHAPES = {"power": "alpha", "log": "z0_m"}


def _onset_config(o: dict, source: str, line: int | None) -> OnsetConfig:
    """``[sailplan.onset]`` as a record: the law's own shape key must be given, the other's not."""
    shape, other = ONSET_SHAPES[o["profile"]], [k for k in ONSET_SHAPES.values() if k != ONSET_SHAPES[o["profile"]]]
    if shape not in o or any(k in o for k in other):
        raise DataError(source, f"[sailplan.onset] profile = '{o['profile']}' takes '{shape}' "
                        f"(not {', '.join(repr(k) for k in other)})", line=line)
    if o["profile"] == "log" and not o["z0_m"] < o["z_ref_m"]:
        raise DataError(source, f"[sailplan.onset] z0_m = {o['z0_m']:g} must lie below z_ref_m = {o['z_ref_m']:g}",
                        line=line)
    return OnsetConfig(profile=o["profile"], shape=float(o[shape]), z_ref_m=float(o["z_ref_m"]),
                       tws_mps=float(o["tws_mps"]), twa_deg=float(o["twa_deg"]),
                       boat_speed_mps=float(o["boat_speed_mps"]))


def _panel_sweeps(doc: dict, sailplan, sweep_names: list, source: str, line) -> tuple:
    """``[[panel_sweep]]``: the grid parsed as ``coefpack sweep --grid`` parses it, on the ``[sailplan]``.

    A panel sweep's surface is ``surface/<name>`` like a ``[[sweep]]``'s, so the names share one space.
    """
    from coefpack.panel.sweep import OUTPUTS, parse_grid

    out, seen = [], set(sweep_names)
    for s in doc.get("panel_sweep", []):
        where = line("panel_sweep", "grid")
        if sailplan is None:
            raise DataError(source, f"[[panel_sweep]] '{s['name']}' needs a [sailplan]: it runs the lattice on "
                            "its sail plan", line=line("panel_sweep", "name"))
        if s["name"] in seen:
            raise DataError(source, f"[[panel_sweep]] '{s['name']}': a [[sweep]] or [[panel_sweep]] already has "
                            "this name (both make surface/<name>)", line=line("panel_sweep", "name"))
        seen.add(s["name"])
        try:
            grid = dict(parse_grid(g) for g in s["grid"])
        except ValueError as exc:
            raise DataError(source, f"[[panel_sweep]] '{s['name']}' grid: {exc}", line=where) from None
        short = [k for k in ("awa_deg", "twist_deg") if len(grid.get(k, ())) < 2]
        if short:
            raise DataError(source, f"[[panel_sweep]] '{s['name']}' grid: needs awa_deg and twist_deg with at "
                            f"least 2 values each (the surface's inputs), not {', '.join(short)}", line=where)
        out.append(PanelSweepConfig(name=s["name"], awa_deg=grid["awa_deg"], twist_deg=grid["twist_deg"],
                                    outputs=tuple(s.get("outputs", OUTPUTS)), n_chord=int(s.get("n_chord", 10)),
                                    n_span=int(s.get("n_span", 40)), wake=s.get("wake", sailplan.wake),
                                    forces=s.get("forces", sailplan.forces), model=s.get("model")))
    return tuple(out)
