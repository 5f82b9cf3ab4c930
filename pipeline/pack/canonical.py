"""The bytes of canonical JSON (:func:`coefpack.pipeline.pack.format.canonical_json`), made fast.

The canonical form is ``json.dumps(doc, sort_keys=True, indent=1, allow_nan=False,
ensure_ascii=False)`` plus a newline. With ``indent`` set, the standard library
encodes in pure Python (its C encoder takes no indent), about 2 µs a value: a
pack's documents hold some 10^5 numbers, and every build encodes each twice more
for the stage cache's checksums (0.4-0.7 s of a build, ``bench/bench_build.py``).
:func:`dumps` writes the same text: lists of floats, most of a pack's bytes, go
through ``float.__repr__`` in one ``map`` (the standard encoder's own float
formatting), strings through the standard encoder's C escaping, and the
structure as ``json`` lays it out. ``tests/test_pack_canonical.py`` compares
the two on every document of the committed packs and on generated documents.

Standard library only: the pack reader shares :mod:`.format`.
"""

from __future__ import annotations

import json.encoder
import math

# The standard encoder's string escaping for ensure_ascii=False (the C function when available).
_string = json.encoder.encode_basestring
_float = float.__repr__
_int = int.__repr__
_CONSTANTS = {True: "true", False: "false", None: "null"}


def dumps(doc) -> str:
    """``json.dumps(doc, sort_keys=True, indent=1, allow_nan=False, ensure_ascii=False)``, the same text.

    Raises ``ValueError`` for a non-finite float and ``TypeError`` for a value
    JSON cannot hold, as ``json.dumps`` does.
    """
    out: list[str] = []
    _value(doc, out, "\n")
    return "".join(out)


def _value(o, out: list, nl: str) -> None:
    """Append the text of ``o``; ``nl`` is the newline and indentation of its own level."""
    kind = type(o)   # the exact types first (most values); subclasses go through ``_other``
    if kind is list:
        _array(o, out, nl)
    elif kind is float:
        out.append(_finite(o))
    elif kind is dict:
        _object(o, out, nl)
    elif kind is str:
        out.append(_string(o))
    else:
        _other(o, out, nl)


def _other(o, out: list, nl: str) -> None:
    """:func:`_value` of the rest, in ``json``'s order of checks (``bool`` is an ``int``)."""
    if isinstance(o, str):
        out.append(_string(o))
    elif o is None or o is True or o is False:
        out.append(_CONSTANTS[o])
    elif isinstance(o, int):
        out.append(_int(o))
    elif isinstance(o, float):
        out.append(_finite(o))
    elif isinstance(o, (list, tuple)):
        _array(o, out, nl)
    elif isinstance(o, dict):
        _object(o, out, nl)
    else:
        raise TypeError(f"Object of type {type(o).__name__} is not JSON serializable")


def _finite(x: float) -> str:
    if not math.isfinite(x):
        raise ValueError(f"Out of range float values are not JSON compliant: {x!r}")
    return _float(x)


def _array(items, out: list, nl: str) -> None:
    if not items:
        out.append("[]")
        return
    inner = nl + " "
    sep = "," + inner
    try:  # a list of floats: float.__repr__ refuses anything else (ints and bools among them)
        text = sep.join(map(_float, items))
    except TypeError:
        pass
    else:
        if "n" in text:  # "nan" or "inf": the only float texts with an "n"
            raise ValueError("Out of range float values are not JSON compliant")
        out += ("[", inner, text, nl, "]")
        return
    out += ("[", inner)
    _value(items[0], out, inner)
    for item in items[1:]:
        out.append(sep)
        _value(item, out, inner)
    out += (nl, "]")


def _object(d: dict, out: list, nl: str) -> None:
    if not d:
        out.append("{}")
        return
    inner = nl + " "
    out.append("{")
    for i, (key, item) in enumerate(sorted(d.items())):
        out += ("," + inner if i else inner, _string(_key(key)), ": ")
        _value(item, out, inner)
    out += (nl, "}")


def _key(key) -> str:
    """A key as ``json`` writes it: strings as they are, numbers and constants as their JSON text."""
    if isinstance(key, str):
        return key
    if key is None or key is True or key is False:
        return _CONSTANTS[key]
    if isinstance(key, int):
        return _int(key)
    if isinstance(key, float):
        return _finite(key)
    raise TypeError(f"keys must be str, int, float, bool or None, not {type(key).__name__}")
