"""The table of model families: the one place the reader, ``verify`` and ``diff`` learn which families exist.

A pack's model key is ``<family>`` or ``<family>/<name>`` (``hull``,
``foil/rudder``); its document has ``kind`` equal to the family. Each
:class:`Family` row names the reader module and class (loaded with
``from_dict(doc)``), whether its keys carry a name, and the document field
that holds its version with the newest version this reader knows.

Adding a model family is one reader module here and one row in
:data:`FAMILIES` (plus its stage row in ``pipeline/stages/__init__.py``).
Importing this table imports no reader module (and numpy only when a model is
loaded), so the reader keeps needing numpy alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import import_module


@dataclass(frozen=True)
class Family:
    """One row of the family table.

    Attributes
    ----------
    family : str
        The first part of the model key and the document's ``kind``.
    module : str
        Reader module below ``coefpack.pipeline.pack.models``.
    reader : str
        Name of the reader class in ``module`` (has ``from_dict(doc)``).
    named : bool
        Whether keys are ``family/<name>`` (one model per sail set, foil,
        sweep) rather than the bare family (one hull).
    version_field : str or None
        Document field with the document's version; ``None`` when the family
        has no version yet.
    supported_version : int or None
        The newest version of ``version_field`` this reader reads.
    version_optional : bool
        Whether a document without ``version_field`` counts as version 1
        (documents written before the field existed).
    """

    family: str
    module: str
    reader: str
    named: bool
    version_field: str | None
    supported_version: int | None
    version_optional: bool = False

    def check_header(self, doc) -> None:
        """The one header check of every reader: ``kind`` is this family, the version one this reader reads.

        Raises ``ValueError`` (``Pack.model`` reports it as a :class:`PackError` naming the pack and key).
        """
        if doc.get("kind") != self.family:
            raise ValueError(f"not a '{self.family}' model document (kind={doc.get('kind')!r})")
        if self.version_field is None:
            return
        version = doc.get(self.version_field, 1 if self.version_optional else None)
        if isinstance(version, bool) or not isinstance(version, int) or not 1 <= version <= self.supported_version:
            raise ValueError(f"{self.family} model {self.version_field} {version!r} is not one this reader reads "
                             f"(1 to {self.supported_version}); update coefpack")

    def reader_class(self):
        """The reader class (imports its module on first use)."""
        return getattr(import_module(f"{__name__}.{self.module}"), self.reader)

    def key(self, name: str | None = None) -> str:
        """The model key of ``name`` in this family (``"foil/rudder"``, ``"hull"``)."""
        return f"{self.family}/{name}" if self.named else self.family


FAMILIES: tuple[Family, ...] = (
    Family("aero", "aero", "AeroModel", named=True, version_field=None, supported_version=None),
    Family("foil", "foil", "FoilModel", named=True, version_field="version", supported_version=1,
           version_optional=True),
    Family("hull", "hull", "HullModel", named=False, version_field="version", supported_version=1,
           version_optional=True),
    Family("surface", "surface", "ResponseSurface", named=True, version_field="form_version", supported_version=1),
)
FAMILY: dict[str, Family] = {f.family: f for f in FAMILIES}


def family_of(key: str) -> Family:
    """The family row of model key ``key``; ``KeyError`` naming the known families otherwise."""
    family = key.split("/")[0]
    if family not in FAMILY:
        raise KeyError(f"no reader for model family '{family}' (known: {', '.join(FAMILY)})")
    return FAMILY[family]
