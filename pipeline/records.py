"""Typed records passed between ingest, the fitting stages and the pack writer.

Configuration records mirror ``campaign.toml`` (see docs/raw-data.md); table
records carry a validated pandas DataFrame in canonical units together with the
source file and the line number of every row, so that any later stage can still
point a user at the offending line.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # annotations only: the no-op build reads records without loading pandas
    import numpy as np
    import pandas as pd


# --------------------------------------------------------------------------- #
# campaign.toml
# --------------------------------------------------------------------------- #
RIG_KEYS = ("E_m", "P_m", "I_m", "J_m", "geometric_span_m")


@dataclass(frozen=True)
class BoatConfig:
    """``[boat]``: rig dimensions (seed 000 eq. 5) and fluid densities, SI.

    The rig (:data:`RIG_KEYS`) is given all together or not at all: only the
    sail stages need it, so a campaign of hull, foil or sweep data alone has
    none (``has_rig`` is false) and keeps the default densities.
    """

    E_m: float | None = None
    P_m: float | None = None
    I_m: float | None = None
    J_m: float | None = None
    geometric_span_m: float | None = None
    rho_air_kgm3: float = 1.25
    rho_water_kgm3: float = 1000.0

    @property
    def has_rig(self) -> bool:
        return self.E_m is not None

    @property
    def reference_area_m2(self) -> float | None:
        """Full-scale reference sail area ``A_ref = 0.5 (E P + I J)`` (seed 000 eq. 5); ``None`` without a rig."""
        if not self.has_rig:
            return None
        return 0.5 * (self.E_m * self.P_m + self.I_m * self.J_m)

    def to_pack_dict(self) -> dict:
        """The pack's ``boat`` object: the keys the campaign gave (no nulls) and ``reference_area_m2``."""
        doc = {k: v for k, v in asdict(self).items() if v is not None}
        if self.has_rig:
            doc["reference_area_m2"] = self.reference_area_m2
        return doc


@dataclass(frozen=True)
class SailConfig:
    """``[[windtunnel.sail]]``: one sail of a per-sail coefficient table (tabulated form)."""

    name: str
    area_m2: float
    z_ce_m: float | None = None  # centre of effort above the balance origin (moments from it when absent)
    x_ce_m: float | None = None  # ... and forward of it, m


@dataclass(frozen=True)
class WindtunnelConfig:
    files: tuple[str, ...]
    model_scale: float
    linear_awa_deg: tuple[float, float]
    noise_free: bool = False               # published tables: fitted exactly (docs/aero.md sec. 9)
    effective_span_m: float | None = None  # S_E when no set has enough points in linear_awa_deg
    sails: tuple[SailConfig, ...] = ()
    drag_in_table: str = "total"           # "profile": a table's cd without induced drag (ORC), CE cl**2 added


@dataclass(frozen=True)
class FoilConfig:
    name: str
    file: str


@dataclass(frozen=True)
class HullConfig:
    file: str


@dataclass(frozen=True)
class SailplanConfig:
    file: str
    twist_deg: tuple[float, float]
    # The lattice's conventions (docs/panel.md), keyword-only: trailing legs "onset" (along the
    # wind) or "body" (aft); forces booked on "all" bound filaments or the "spanwise" ones only.
    wake: str = field(default="onset", kw_only=True)
    forces: str = field(default="all", kw_only=True)
    lattice: str = field(default="ring", kw_only=True)  # vortex "ring"s, or "horseshoe"s (AeroSandbox), "planar" (AVL)
    mirror_z_m: float | None = None
    sail_sets: tuple["SailSetConfig", ...] = ()  # which surfaces make each sail set (its own twist rates)
    onset: "OnsetConfig | None" = None  # [sailplan.onset]: the wind gradient; None: uniform onset


@dataclass(frozen=True)
class OnsetConfig:
    """``[sailplan.onset]``: the true wind's gradient and the sailing condition of the twisted onset
    (:func:`coefpack.panel.onset.twisted_onset`); ``shape`` is the power law's ``alpha`` or the log
    law's ``z0_m``."""

    profile: str
    shape: float
    z_ref_m: float
    tws_mps: float
    twa_deg: float
    boat_speed_mps: float


@dataclass(frozen=True)
class SailSetConfig:
    """``[[sailplan.sail_set]]``: the sail-plan surfaces of one wind-tunnel sail set and its reference lift."""

    name: str
    surfaces: tuple[str, ...]
    cl_ref: float | None = None  # None: the twist stage's default (CL_REF)


@dataclass(frozen=True)
class SweepConfig:
    name: str
    file: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    moment_point_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    vpp_origin_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    reference_area_m2: float | None = None
    reference_length_m: float | None = None
    model: str | None = None  # force a surface family ("spline", "rbf", "polynomial")
    #: Inputs that together define one design or run (leave-one-group-out CV).
    groups: tuple[str, ...] = ()
    #: The campaign says the points are independent: row-wise k-fold CV.
    independent: bool = False


@dataclass(frozen=True)
class PanelSweepConfig:
    """``[[panel_sweep]]``: the campaign's sail plan through the vortex lattice over a trim grid
    (``coefpack.panel.sweep``), fitted by the sweeps stage into ``surface/<name>``."""

    name: str
    awa_deg: tuple[float, ...]
    twist_deg: tuple[float, ...]
    outputs: tuple[str, ...]
    n_chord: int = 10
    n_span: int = 40
    wake: str = "onset"
    forces: str = "all"
    model: str | None = None  # force a surface family, as a [[sweep]]'s model


@dataclass(frozen=True)
class CampaignConfig:
    """The whole of ``campaign.toml``, validated. Absent sections are ``None`` / empty."""

    name: str
    title: str
    synthetic: bool
    boat: BoatConfig = field(default_factory=BoatConfig)
    windtunnel: WindtunnelConfig | None = None
    foils: tuple[FoilConfig, ...] = ()
    hull: HullConfig | None = None
    sailplan: SailplanConfig | None = None
    sweeps: tuple[SweepConfig, ...] = ()
    qa: dict = field(default_factory=dict)  # [qa] gates, as written (see docs/qa.md)
    panel_sweeps: tuple[PanelSweepConfig, ...] = ()


# --------------------------------------------------------------------------- #
# Validated tables
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class Table:
    """One validated CSV file.

    ``frame`` holds canonical column names and units (``awa_deg``, ``u_mps``,
    ``fly_mm`` ...). ``lines`` is the 1-based line number in ``path`` of each
    row, for error messages and QA reports. ``path`` is relative to the
    campaign folder.
    """

    path: str
    frame: pd.DataFrame
    lines: np.ndarray
    kind: str = ""  # "windtunnel-forces", "windtunnel-coefficients", "foil", "hull", "sailplan", "sweep"

    def line_of(self, row: int) -> int:
        return int(self.lines[row])


@dataclass(frozen=True)
class Exclusion:
    """A row the pipeline left out on purpose, with the reason (reported in QA)."""

    path: str
    line: int
    case_id: str
    reason: str


@dataclass(frozen=True)
class Sailplan:
    """Sail-plan geometry for the vortex-lattice stage: sections or a mesh file."""

    path: str
    sections: pd.DataFrame | None  # columns of the contract, rows foot to head per surface
    mesh_path: str | None = None   # absolute path of an .stl/.obj/.ply to slice instead
    lines: tuple[int, ...] | None = None  # source line of each row of ``sections``, for errors


@dataclass(frozen=True)
class Campaign:
    """Everything ingest validated: the configuration and one table per file."""

    root: str
    config: CampaignConfig
    windtunnel: tuple[Table, ...] = ()
    foils: dict = field(default_factory=dict)      # foil name -> Table
    hull: Table | None = None
    sailplan: Sailplan | None = None
    sweeps: dict = field(default_factory=dict)     # sweep name -> Table
    exclusions: tuple[Exclusion, ...] = ()
    raw_sha256: dict = field(default_factory=dict)  # relative path -> sha256 of the raw bytes


# --------------------------------------------------------------------------- #
# Stage outputs
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class TwistRates:
    """Twist rates from the vortex-lattice solver (seed 000 eq. 9-10)."""

    dcd_dtwist_per_deg: float
    dvce_dtwist_per_deg: float
    dcd_dtwist_stderr: float
    dvce_dtwist_stderr: float
    cl_ref: float
    awa_deg: float
    r2_cd: float
    r2_vce: float
    twist_range_deg: tuple[float, float]  # the twists the rates were fitted over; sailed() refuses others
    sail_set: str = ""                    # the wind-tunnel sail set whose sails were in the lattice
    surfaces: tuple[str, ...] = ()        # those sails (sail-plan surface names)
    cl_range: tuple[float, float] = ()    # lifts the rates hold for (cl_ref -+ the sensitivity step)
    # cov(dcd/dtwist, dvce/dtwist) per deg^2 from the two line fits of the same lattice runs
    # (twist_lines.joint_slope_covariance); 0 in rates made before it was stored
    dcd_dvce_dtwist_covariance: float = 0.0


@dataclass(frozen=True)
class StageOutput:
    """What a fitting stage hands to the pack writer.

    ``models`` maps a model key (``"aero/upwind"``, ``"foil/daggerboard"``,
    ``"hull"``, ``"surface/bem-sails"``) to its JSON document, which the
    matching reader class in ``pipeline/pack/models`` loads. ``qa`` maps a QA
    key to a JSON document for the report. Documents hold only JSON types
    (no NaN: the writer refuses them).
    """

    models: dict = field(default_factory=dict)
    qa: dict = field(default_factory=dict)
    notes: tuple[str, ...] = ()
