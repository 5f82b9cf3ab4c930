"""Conformance vectors: inputs and the reference reader's outputs, in every pack.

For each model the build writes ``conformance/<family>-<name>.json``: a few
dozen deterministic points inside the model's validity range, what this
reader computes there, and the tolerance another reader must meet. ``coefpack
verify`` re-evaluates them; a reader in another language tests itself against
them (docs/pack-format.md, "Conformance vectors").

The points are the additive recurrence of M. Roberts, "The unreasonable
effectiveness of quasirandom sequences" (2018): point ``i`` of ``d`` inputs is
``frac(0.5 + i * alpha)`` with ``alpha_j = phi_d**-(j+1)`` and ``phi_d`` the
real root of ``x**(d+1) = x + 1``, mapped into the validity box shrunk by 2 %
per side; points a model's validity hull refuses are skipped. No RNG: the
vectors depend on the box alone.

Needs numpy only (the models' own dependency).
"""

from __future__ import annotations

import json
from typing import Callable, Mapping, NamedTuple

import numpy as np

FORM_VERSION = 1
N_POINTS = 24
RTOL = 1e-9          # relative to the largest |output| of the vector: the tolerance stored with it
FOLDER = "conformance"


class Method(NamedTuple):
    """One evaluation method of a model family, behind one calling convention."""

    name: str
    inputs: Callable      # model -> tuple of input names
    box: Callable         # model -> (lower, upper) arrays over the inputs
    call: Callable        # (model, {input: ndarray}) -> {output: ndarray}


FOIL_INPUTS = ("u_mps", "leeway_deg", "pitch_deg", "fly_mm")
HULL_INPUTS = ("u_mps", "buoyancy_m3")


def _box(model):
    return np.asarray(model.validity.lower, float), np.asarray(model.validity.upper, float)


def _sailed_box(model):  # flat in [0, 1]; twist held at 0, which every sail set accepts
    lo, hi = _box(model)
    return np.r_[lo, 0.0], np.r_[hi, 1.0]


def _values(evaluation) -> dict:
    return {k: np.asarray(v, float) for k, v in dict(evaluation).items()}


# family -> its methods (the reader contract, docs/pack-format.md)
METHODS: dict[str, tuple[Method, ...]] = {
    "aero": (
        Method("coefficients", lambda m: ("awa_deg",), _box,
               lambda m, x: _values(m.coefficients(x["awa_deg"]))),
        Method("sailed", lambda m: ("awa_deg", "flat"), _sailed_box,
               lambda m, x: _values(m.sailed(x["awa_deg"], x["flat"], 0.0))),
    ),
    "foil": (Method("force_areas", lambda m: FOIL_INPUTS, _box,
                    lambda m, x: _values(m.force_areas(*(x[n] for n in FOIL_INPUTS))._asdict())),),
    "hull": (Method("resistance_n", lambda m: HULL_INPUTS, _box,
                    lambda m, x: {"resistance_n": np.asarray(m.resistance_n(x["u_mps"], x["buoyancy_m3"]), float)}),),
    "surface": (Method("predict", lambda m: tuple(m.inputs), _box, lambda m, x: _values(m.predict(**x))),),
}


def _factory(family: str):
    from .models import FAMILY  # the family table (pipeline/pack/models/__init__.py)

    return FAMILY[family].reader_class().from_dict


def recurrence_points(*, n_points: int, n_inputs: int, start: int = 0) -> np.ndarray:
    """Points ``start .. start+n_points-1`` of Roberts' R_d sequence in [0, 1)^d."""
    phi = 2.0
    for _ in range(64):  # fixed point of x = (1 + x)**(1/(d+1))
        phi = (1.0 + phi) ** (1.0 / (n_inputs + 1))
    alpha = phi ** -np.arange(1, n_inputs + 1, dtype=float)
    i = np.arange(start + 1, start + n_points + 1, dtype=float)[:, None]
    return np.mod(0.5 + i * alpha, 1.0)


def inside_points(model, method: Method, *, n_points: int = N_POINTS) -> np.ndarray:
    """``n_points`` deterministic points inside ``model``'s validity, shape (n, d)."""
    lo, hi = method.box(model)
    unit = recurrence_points(n_points=50 * n_points, n_inputs=lo.size)
    points = lo + (0.02 + 0.96 * unit) * (hi - lo)
    k = len(model.validity.names)
    points = points[~model.validity.outside(points[:, :k])]
    if points.shape[0] < n_points:
        raise ValueError(f"only {points.shape[0]} of {50 * n_points} conformance points fall inside the validity hull")
    return points[:n_points]


def vectors(family: str, document: Mapping) -> dict:
    """The conformance document of one model document."""
    model = _factory(family)(document)
    cases = []
    for method in METHODS[family]:
        points = inside_points(model, method)
        inputs = {name: points[:, j] for j, name in enumerate(method.inputs(model))}
        outputs = method.call(model, inputs)
        cases.append({
            "method": method.name,
            "inputs": {k: v.tolist() for k, v in inputs.items()},
            "outputs": {k: v.tolist() for k, v in outputs.items()},
            # |y - y_ref| <= atol[output] for every point: RTOL of the output's largest magnitude
            "atol": {k: RTOL * max(float(np.max(np.abs(v))), 1e-300) for k, v in outputs.items()},
        })
    if family == "aero":  # sailed at twist 0: the twist input is part of the call
        cases[1]["fixed_inputs"] = {"twist_deg": 0.0}
    return {"form_version": FORM_VERSION, "family": family, "cases": cases}


def conformance_file(model_file: str) -> str:
    """``models/aero-upwind.json`` -> ``conformance/aero-upwind.json``."""
    return f"{FOLDER}/{model_file.split('/', 1)[1]}"


def vector_files(models: Mapping) -> dict[str, dict]:
    """Conformance documents of ``assemble``'s ``models`` ((index entry, document) pairs), by file path."""
    return {conformance_file(entry["file"]): vectors(entry["kind"], doc) for entry, doc in models.values()}


def check(pack) -> int:
    """Re-evaluate every conformance vector of ``pack``; return how many points were checked.

    Raises ``ValueError`` naming the model, method, output and point on the first mismatch.
    """
    n = 0
    for key in pack.models:
        entry = pack.entry(key)
        name = conformance_file(entry["file"])
        if name not in pack.files:
            raise ValueError(f"model '{key}' has no conformance vectors ({name})")
        doc = json.loads(pack.files[name])
        model = _factory(entry["kind"])(pack.document(key))
        methods = {m.name: m for m in METHODS[entry["kind"]]}
        for case in doc["cases"]:
            inputs = {k: np.asarray(v, float) for k, v in case["inputs"].items()}
            got = methods[case["method"]].call(model, inputs)
            for output, want in case["outputs"].items():
                err = np.abs(got[output] - np.asarray(want, float))
                bad = np.flatnonzero(err > case["atol"][output])
                if bad.size:
                    raise ValueError(f"model '{key}' {case['method']} {output} at point {bad[0]}: "
                                     f"{got[output][bad[0]]!r} != {want[bad[0]]!r} (atol {case['atol'][output]:g})")
            n += len(next(iter(inputs.values())))
    return n
