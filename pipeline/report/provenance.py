"""Before a release: the build is what the repository's raw data and code make today.

A pack names the SHA-256 of every raw file it was built from and of the code
that built it (``provenance``). Verification alone cannot catch a model edited
by hand with its manifest recomputed: the hashes of the manifest are then
right. A release therefore also checks, against the campaign folder it came
from, that

1. every raw file the build read is unchanged (same paths, same SHA-256),
2. the code that built it is the code of this checkout (``code_sha256``), and
3. a rebuild (from the stage cache when one is given: seconds) gives the same
   documents and tables within the reproducibility tolerance
   (docs/reproducibility.md), so a hand-edited number never becomes a release.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import CoefpackError

NOT_SELECTED = "not selected for this build"


def check_provenance(pack, *, campaign_dir, cache_dir=None) -> None:
    """Refuse (``CoefpackError``, one line) a pack that ``campaign_dir`` and this code do not rebuild.

    Parameters
    ----------
    pack : coefpack.pipeline.pack.reader.Pack
        The verified build about to be released.
    campaign_dir : path
        The raw-data folder it claims to come from (``raw_data/<campaign>``).
    cache_dir : path, optional
        Stage cache for the rebuild (``fits/.cache``); without one every stage is refitted.

    The rebuild is compared within the reproducibility policy's tolerance
    whatever tolerance the changelog is written with: a build made on
    another machine is the same build, and a difference beyond that noise is
    not one the fit made.
    """
    from ..build import Build
    from ..cache import code_sha256
    from ..campaign import load_campaign_config
    from ..ingest import ingest
    from ..reproducibility import POLICY, compare_packs

    campaign_dir = Path(campaign_dir)
    where = f"release of {pack.campaign}"
    if not (campaign_dir / "campaign.toml").is_file():
        raise CoefpackError(f"{where}: {campaign_dir} holds no campaign.toml to check the build against "
                            "(--campaign-dir names the raw-data folder)")
    if load_campaign_config(campaign_dir).name != pack.campaign:
        raise CoefpackError(f"{where}: {campaign_dir} is another campaign's folder")
    recorded = dict(pack.provenance.get("raw_files", {}))
    today = ingest(campaign_dir).raw_sha256
    for name in sorted(set(recorded) | set(today)):
        if recorded.get(name) != today.get(name):
            state = ("is new" if name not in recorded else "is gone" if name not in today else "has changed")
            raise CoefpackError(f"{where}: raw file {campaign_dir / name} {state} since the build; rebuild first")
    if pack.provenance.get("code_sha256") != code_sha256("coefpack.pipeline.build"):
        raise CoefpackError(f"{where}: the build was made by other code than this checkout's "
                            f"(code sha256 {str(pack.provenance.get('code_sha256'))[:16]}...); rebuild first")
    selected = [s for s in _stages() if pack.missing.get(s) != NOT_SELECTED]
    rebuilt = Build(campaign_dir, cache_dir=cache_dir, stages=selected).run().files
    found = compare_packs(pack.files, rebuilt, tolerance=POLICY)
    if not found.same:
        place, _, _ = found.differences[0]
        raise CoefpackError(f"{where}: {place} is not what the raw data and code build today "
                            f"({len(found.differences)} value(s) differ); a pack is released only as built")


def _stages() -> tuple[str, ...]:
    from ..stages import STAGE_NAMES  # the stage table (pipeline/stages/__init__.py)

    return STAGE_NAMES
