"""coefpack: raw yacht-performance data to versioned, checksummed coefficient packs.

``from coefpack import load_pack`` is the public reader (docs/pack-format.md).
It needs numpy only; the fitting pipeline lives in :mod:`coefpack.pipeline`.
"""



def __getattr__(name):
    # ``__version__`` is looked up on first use (PEP 562): importlib.metadata costs every command
    # line start 30-130 ms, and only a build records the version.
    if name != "__version__":
        raise AttributeError(f"module 'coefpack' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("coefpack")
    except PackageNotFoundError:  # running from a source tree that is not installed
        value = "0+unknown"
    globals()["__version__"] = value
    return value


def load_pack(path):
    """Open and verify a coefficient pack (a folder or a ``.zip`` archive).

    See :func:`coefpack.pipeline.pack.reader.load_pack`.
    """
    from coefpack.pipeline.pack.reader import load_pack as _load

    return _load(path)


__all__ = ["load_pack", "__version__"]
