"""coefpack: raw yacht-performance data to versioned, checksummed coefficient packs.

``from coefpack import load_pack`` is the public reader (docs/pack-format.md).
It needs numpy only; the fitting pipeline lives in :mod:`coefpack.pipeline`.
"""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("coefpack")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"


def load_pack(path):
    """Open and verify a coefficient pack (a folder or a ``.zip`` archive).

    See :func:`coefpack.pipeline.pack.reader.load_pack`.
    """
    from coefpack.pipeline.pack.reader import load_pack as _load

    return _load(path)


__all__ = ["load_pack", "__version__"]
