"""Hostile campaign inputs (issue 16): non-finite and absurd numbers, NUL bytes, huge files, OS errors.

Truth: each case must stop with a :class:`DataError` naming the file, the line
and (for CSV) the column or (for TOML) the key; the CLI must print one line,
exit 1 and leave the previous build untouched.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from coefpack.pipeline import csvfile, ingest as ingest_mod
from coefpack.pipeline.errors import DataError
from coefpack.pipeline.ingest import ingest

from conftest import CAMPAIGN_TOML, FILES, run_cli, tree_digest, write_campaign
from faultkit import hull_campaign

# (label, text replaced in CAMPAIGN_TOML, replacement, key named, the line the error must name)
TOML_VALUES = [
    ("nan length", "E_m = 2.5", "E_m = nan", "boat.E_m", "E_m = nan"),
    ("inf scale", "model_scale = 5.6", "model_scale = inf", "windtunnel.model_scale", "model_scale = inf"),
    ("-inf twist", "twist_deg = [0.0, 20.0]", "twist_deg = [-inf, 20.0]", "sailplan.twist_deg.0",
     "twist_deg = [-inf, 20.0]"),
    ("nan range", "linear_awa_deg = [10.0, 25.0]", "linear_awa_deg = [10.0, nan]", "windtunnel.linear_awa_deg.1",
     "linear_awa_deg = [10.0, nan]"),
    ("1e308 density", "rho_air_kgm3 = 1.25", "rho_air_kgm3 = 1e308", "boat.rho_air_kgm3", "rho_air_kgm3 = 1e308"),
    ("-1e308 mirror", "mirror_z_m = 0.0", "mirror_z_m = -1e308", "sailplan.mirror_z_m", "mirror_z_m = -1e308"),
    ("nan area", "reference_area_m2 = 16.8", "reference_area_m2 = nan", "sweep.0.reference_area_m2",
     "reference_area_m2 = nan"),
    ("nan r2", "[[sweep]]", "[qa]\nmin_r2 = nan\n\n[[sweep]]", "qa.min_r2", "min_r2 = nan"),
]


@pytest.mark.parametrize("label,old,new,key,marker", TOML_VALUES, ids=[c[0] for c in TOML_VALUES])
def test_non_finite_or_absurd_toml_floats_name_line_and_key(tmp_path, label, old, new, key, marker):
    assert old in CAMPAIGN_TOML
    toml = CAMPAIGN_TOML.replace(old, new, 1)
    root = write_campaign(tmp_path / "c", toml=toml)
    with pytest.raises(DataError) as info:
        ingest(root)
    assert info.value.path.endswith("campaign.toml") and info.value.line == toml.splitlines().index(marker) + 1
    assert f"'{key}'" in str(info.value)
    assert ("not a finite number" in str(info.value)) != ("1e+308" in str(info.value))


@pytest.mark.parametrize("scale", ["0.5", "32809"])
def test_model_scale_outside_its_physical_range_names_line_and_key(tmp_path, scale):
    toml = CAMPAIGN_TOML.replace("model_scale = 5.6", f"model_scale = {scale}")
    with pytest.raises(DataError, match=r"'windtunnel.model_scale' = \S+ is outside \[1, 1000\]") as info:
        ingest(write_campaign(tmp_path / "c", toml=toml))
    assert info.value.line == toml.splitlines().index(f"model_scale = {scale}") + 1


def test_largest_sane_toml_float_is_accepted(tmp_path):
    root = write_campaign(tmp_path / "c", toml=CAMPAIGN_TOML.replace("reference_area_m2 = 16.8",
                                                                     "reference_area_m2 = 1e6"))
    assert ingest(root).config.sweeps[0].reference_area_m2 == 1e6


@pytest.mark.parametrize("char", ["\\u0000", "\\u001f", "\\t"])
def test_control_character_in_a_toml_path_is_one_line(tmp_path, char):
    toml = CAMPAIGN_TOML.replace('file = "cfd/hull.csv"', f'file = "cfd/hu{char}ll.csv"')
    root = write_campaign(tmp_path / "c", toml=toml)
    line = toml.splitlines().index(f'file = "cfd/hu{char}ll.csv"') + 1
    with pytest.raises(DataError, match="control characters are not allowed in a path") as info:
        ingest(root)
    assert info.value.line == line
    result = run_cli("build", str(root), "--out", str(tmp_path / "out"), "--no-cache")
    assert result.returncode == 1 and len(result.stderr.strip().splitlines()) == 1
    assert f"campaign.toml, line {line}" in result.stderr and not (tmp_path / "out").exists()


# (file, column, header name as written, value) -- one per column kind and unit conversion
CSV_VALUES = [
    ("cfd/hull.csv", "resistance_n", "1e308"),      # force
    ("cfd/hull.csv", "u_mps", "-1e308"),            # speed
    ("cfd/hull.csv", "buoyancy_m3", "2e6"),         # volume, just beyond its bound
    ("cfd/daggerboard.csv", "fly_m", "1e308"),      # length: would overflow in the conversion to mm
    ("cfd/daggerboard.csv", "leeway_rad", "1e308"), # angle
    ("cfd/daggerboard.csv", "u_kts", "1e300"),      # speed in another unit
    ("windtunnel/upwind.csv", "md_nm", "1e308"),    # moment
    ("bem/sails.csv", "cfx", "1e308"),              # coefficient
    ("bem/sails.csv", "m_tv", "-1e7"),              # normalized parameter
]


@pytest.mark.parametrize("rel,column,value", CSV_VALUES, ids=[f"{c[1]}={c[2]}" for c in CSV_VALUES])
def test_absurd_csv_cells_name_file_line_and_column(tmp_path, rel, column, value):
    text = FILES[rel]
    lines = text.splitlines()
    header_at = next(i for i, ln in enumerate(lines) if not ln.startswith("#"))
    names = lines[header_at].split(",")
    cells = lines[header_at + 2].split(",")
    cells[names.index(column)] = value
    lines[header_at + 2] = ",".join(cells)
    root = write_campaign(tmp_path / "c", files={**FILES, rel: "\n".join(lines) + "\n"})
    with pytest.raises(DataError) as info:
        ingest(root)
    assert info.value.path.endswith(rel) and info.value.line == header_at + 3 and info.value.column == column
    assert "a unit or typing slip" in str(info.value)


def test_large_but_physical_cells_are_kept_exactly(tmp_path):
    text = FILES["cfd/hull.csv"].replace("h4,6,0.2,260", "h4,6,0.2,9.5e8")  # a 950 MN resistance: finite, sane
    campaign = ingest(write_campaign(tmp_path / "c", files={**FILES, "cfd/hull.csv": text}))
    assert campaign.hull.frame["resistance_n"].tolist() == [60.0, 110.0, 150.0, 9.5e8]


def test_oversize_file_is_refused_before_it_is_read(tmp_path, monkeypatch):
    root = write_campaign(tmp_path / "c")
    huge = root / "cfd" / "hull.csv"
    with open(huge, "r+b") as f:  # sparse: 200 MB that cost no disk
        f.truncate(200 * 2**20)
    read = []
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: read.append(self.name) or real(self))
    with pytest.raises(DataError, match=r"200.0 MB; a raw file may hold at most 32 MB") as info:
        ingest(root)
    assert info.value.path.endswith("cfd/hull.csv") and "hull.csv" not in read


def test_row_limit_stops_at_the_first_row_beyond(tmp_path, monkeypatch):
    monkeypatch.setattr(csvfile, "MAX_ROWS", 3)
    root = write_campaign(tmp_path / "c")
    with pytest.raises(DataError, match="more than 3 data rows") as info:
        ingest(root)
    # upwind.csv and daggerboard.csv hold 3 rows each; hull.csv (header on line 1) has a 4th on line 5.
    assert info.value.path.endswith("cfd/hull.csv") and info.value.line == 5


def test_os_error_at_the_output_is_one_line_and_nothing_is_lost(tmp_path):
    campaign = hull_campaign(tmp_path / "hull-only")
    blocker = tmp_path / "fits"
    blocker.write_text("a file where the output folder should go")
    before = tree_digest(tmp_path)
    result = run_cli("build", str(campaign), "--out", str(blocker / "pack"), "--no-cache")
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 1 and len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert str(blocker) in lines[0]
    assert tree_digest(tmp_path) == before


def test_os_error_line_names_the_output_when_the_error_has_no_path():
    from coefpack.pipeline.cli import _os_error_line

    full = OSError(28, "No space left on device")
    assert _os_error_line(full, Path("fits/x")) == "writing fits/x: No space left on device"
    denied = PermissionError(13, "Permission denied", "/ro/pack.json")
    assert _os_error_line(denied, None) == "/ro/pack.json: Permission denied"


def test_permission_denied_on_a_raw_file_is_one_line(tmp_path, monkeypatch, capsys):
    """Root reads any file, so the refusal is injected where the OS would raise it."""
    from coefpack.pipeline.cli import main

    campaign = hull_campaign(tmp_path / "hull-only")
    (tmp_path / "fits").mkdir()
    real = Path.read_bytes

    def denied(self):
        if self.name == "hull.csv":
            raise PermissionError(13, "Permission denied", str(self))
        return real(self)

    monkeypatch.setattr(Path, "read_bytes", denied)
    assert main(["build", str(campaign), "--out", str(tmp_path / "fits" / "p"), "--no-cache"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: {campaign / 'cfd' / 'hull.csv'}: Permission denied"]
    assert not (tmp_path / "fits" / "p").exists()
