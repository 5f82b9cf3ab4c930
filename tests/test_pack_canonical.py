"""The fast canonical JSON (pipeline/pack/canonical.py) writes exactly the standard library's text.

Every pack's checksum, the stage cache's entries and the releases' bytes depend on
this text, so it is compared with ``json.dumps(..., sort_keys=True, indent=1,
allow_nan=False, ensure_ascii=False)`` on every JSON document of the committed
packs (data neither encoder made for the test) and on generated documents with
the corner cases of the standard encoder: bools among numbers, float and int
subclasses, tuples, non-string keys, empty containers, escapes and non-ASCII text.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coefpack.pipeline.pack import canonical
from coefpack.pipeline.pack.format import canonical_json

ROOT = Path(__file__).resolve().parents[1]
RELEASES = ROOT / "fits" / "releases"


def reference(doc) -> str:
    return json.dumps(doc, sort_keys=True, indent=1, allow_nan=False, ensure_ascii=False)


def test_every_document_of_the_committed_releases_is_written_as_the_standard_encoder_writes_it():
    files = sorted(RELEASES.rglob("*.json"))
    assert len(files) > 50            # the three campaigns' releases are committed
    for path in files:
        doc = json.loads(path.read_bytes())
        assert canonical.dumps(doc) == reference(doc), path
        # the files were written canonically, so the text round-trips to their bytes
        assert canonical_json(doc) == path.read_bytes(), path


scalars = (st.none() | st.booleans() | st.integers(min_value=-10**30, max_value=10**30)
           | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=8))
keys = st.text(max_size=6) | st.integers(-5, 5) | st.booleans() | st.none() | st.floats(-1e3, 1e3)
documents = st.recursive(
    scalars,
    lambda inner: (st.lists(inner, max_size=6) | st.lists(st.floats(allow_nan=False, allow_infinity=False),
                                                          max_size=6)
                   | st.lists(inner, max_size=4).map(tuple)
                   | st.dictionaries(st.text(max_size=6), inner, max_size=5)),
    max_leaves=40)


@settings(max_examples=400, deadline=None)
@given(documents)
def test_generated_documents_are_written_as_the_standard_encoder_writes_them(doc):
    assert canonical.dumps(doc) == reference(doc)


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(keys, scalars, max_size=6))
def test_keys_of_every_json_kind_are_written_as_the_standard_encoder_writes_them(doc):
    try:
        expected = reference(doc)
    except TypeError:                  # keys of several kinds cannot be sorted: both refuse
        with pytest.raises(TypeError):
            canonical.dumps(doc)
        return
    assert canonical.dumps(doc) == expected


@pytest.mark.parametrize("doc", [
    [1.0, True, 2.5],                                # a bool among floats is "true", not "1.0"
    [np.float64(0.1), np.float64(-3e-300)],          # float subclasses print as floats
    [1, 2.0, "x", None, [], {}],
    {"é": "\u2028 \" \\ \n"},                        # escapes and non-ASCII text
    (1.5, (2.5,)),
    [[0.1, 0.2], [0.3]],
    -0.0,
    {2: "a", -1: "b"}, {2.5: "b", 0.1: "a"}, {True: "c"}, {None: "d"},
])
def test_corner_cases_of_the_standard_encoder(doc):
    assert canonical.dumps(doc) == reference(doc)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("where", [lambda x: x, lambda x: [0.5, x], lambda x: {"a": [x]}, lambda x: {x: 1}])
def test_non_finite_numbers_are_refused_as_the_standard_encoder_refuses_them(bad, where):
    doc = where(bad)
    with pytest.raises(ValueError):
        reference(doc)
    with pytest.raises(ValueError):
        canonical.dumps(doc)


@pytest.mark.parametrize("bad", [{1, 2}, b"bytes", np.int64(3), object()])
def test_values_json_cannot_hold_are_refused_as_the_standard_encoder_refuses_them(bad):
    with pytest.raises(TypeError):
        reference([bad])
    with pytest.raises(TypeError):
        canonical.dumps([bad])
