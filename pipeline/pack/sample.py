"""Perturbed packs drawn from the covariances a pack stores (numpy only).

What :mod:`coefpack.vpp.bands` samples and differentiates the polar with.
Every model family that stores its uncertainty exposes it here as one
*factor* ``G`` (parameters x directions) and a way to apply a change of its
parameters to the model document: a draw is ``theta = theta_hat + G z`` with
``z`` standard normal, so ``Cov(theta) = G G^T`` reproduces the stored
covariance (docs/uncertainty.md):

* ``foil/<name>``: per force area, the regression's parameter covariance
  (``quantities.<area>.covariance``), its symmetric square root; the three
  areas are independent, so ``G`` is block diagonal;
* ``aero/<set>``: the joint covariance of ``S_E, CE``, the twist rates and
  ``cs`` (``uncertainty.parameters``), and for each smoothed curve the stored
  factor of its spline coefficients' posterior (``uncertainty.curves``);
* ``hull``: the factor ``F`` of its spline coefficients' covariance
  (``std.spline``, written by the hull stage); a document without it (packs
  built before) is left out by :func:`uncertain_models`.

:class:`SampledPack` is a :class:`~coefpack.pipeline.pack.reader.Pack` whose
model documents are replaced in memory: readers built from it are the
ordinary ones, so a consumer cannot tell a draw from a pack it loaded.
"""

from __future__ import annotations

import copy
import json
from typing import Mapping

import numpy as np

from . import numerics
from .reader import Pack


def _sqrt_psd(cov: np.ndarray) -> np.ndarray:
    """Factor ``G`` with ``G G^T = cov`` (eigen-decomposition; directions of zero variance dropped)."""
    cov = np.asarray(cov, float)
    ev, vec = np.linalg.eigh(0.5 * (cov + cov.T))
    keep = ev > 1e-14 * max(float(ev[-1]), 1e-300)
    return vec[:, keep] * np.sqrt(ev[keep])


def local_directions(rows: np.ndarray, rel_tol: float = 1e-9) -> list[np.ndarray]:
    """Orthonormal basis of the row space of ``rows`` (points x directions of ``z``).

    ``rows = B(x) F``: how each unit direction of ``z`` moves the model's value
    at each point. A direction orthogonal to every row leaves all those values
    unchanged; the basis (right singular vectors, one per singular value above
    ``rel_tol`` of the largest) carries the whole variance of the values
    (``sum_k (rows v_k)(rows v_k)^T = rows rows^T``).
    """
    rows = np.atleast_2d(np.asarray(rows, float))
    _, sv, vt = np.linalg.svd(rows, full_matrices=False)
    keep = sv > rel_tol * max(float(sv[0]) if sv.size else 0.0, 1e-300)
    vt = vt[keep]
    # sign fixed by the largest entry: the same rows give the same steps on any LAPACK
    sign = np.sign(vt[np.arange(vt.shape[0]), np.argmax(np.abs(vt), axis=1)])
    return list(vt * np.where(sign == 0, 1.0, sign)[:, None])


def block_diagonal(blocks) -> np.ndarray:
    """The block-diagonal matrix of 2-D ``blocks`` (rectangular blocks allowed)."""
    out = np.zeros((sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)))
    i = j = 0
    for b in blocks:
        out[i:i + b.shape[0], j:j + b.shape[1]] = b
        i, j = i + b.shape[0], j + b.shape[1]
    return out


class _Foil:
    """Parameters of a foil document: every force area's regression coefficients, in covariance order."""

    def __init__(self, doc: Mapping):
        self.slots, blocks = [], []
        for q in sorted(doc["quantities"]):
            names = list(doc["quantities"][q]["covariance_order"])
            self.slots += names
            blocks.append(_sqrt_psd(np.asarray(doc["quantities"][q]["covariance"], float)))
        self.factor = block_diagonal(blocks)
        if len(set(self.slots)) != len(self.slots):
            raise ValueError(f"foil/{doc['name']}: a coefficient is shared by two force areas; "
                             "their covariances would need a joint block")

    def directions(self, at=None) -> list[tuple[str, np.ndarray]]:
        """``(label, unit step in z)`` along every principal direction of the covariance (each column of
        ``factor``), wherever the foil is evaluated (``at`` is not used)."""
        return [(f"direction {k}", z) for k, z in enumerate(np.eye(self.factor.shape[1]))]

    def apply(self, doc: dict, delta: np.ndarray) -> dict:
        out = copy.deepcopy(doc)
        for name, d in zip(self.slots, delta):
            out["coefficients"][name]["estimate"] = float(out["coefficients"][name]["estimate"]) + float(d)
        return out


#: Where each parameter of ``uncertainty.parameters`` lives in an aero document.
_AERO_SLOTS = {"effective_span_m": ("effective_span", "effective_span_m"), "ce": ("effective_span", "ce"),
               "dcd_dtwist_per_deg": ("twist", "dcd_dtwist_per_deg"),
               "dvce_dtwist_per_deg": ("twist", "dvce_dtwist_per_deg"), "cs": ("cs", "value")}


class _Aero:
    """Parameters of an aero document: ``uncertainty.parameters``, then each curve's spline coefficients."""

    def __init__(self, doc: Mapping):
        u = doc["uncertainty"]
        self.names = list(u["parameters"]["names"])
        blocks = [_sqrt_psd(np.asarray(u["parameters"]["covariance"], float))]
        self.curves = []
        for c in sorted(u["curves"]):
            f = np.asarray(u["curves"][c]["factor"], float)
            self.curves.append((c, f.shape[0]))
            blocks.append(f)
        self.factor = block_diagonal(blocks)
        self._curve_factors = dict(zip((c for c, _ in self.curves), blocks[1:]))
        self._splines = {c: numerics.TensorBSpline.from_dict(doc["curves"][c]) for c, _ in self.curves}
        self._columns = np.cumsum([0] + [b.shape[1] for b in blocks])

    def directions(self, at=None) -> list[tuple[str, np.ndarray]]:
        """``(label, unit step in z)`` that move the model where it is evaluated.

        ``at``: ``{"awa_deg": angles}`` of the operating point(s). Every principal
        direction of the parameters, and per curve the orthonormal directions
        that change its values at those angles (:func:`local_directions`); the
        others leave those values unchanged. Without ``at``, every column of
        the factor. At an optimum only the models' values at the operating
        point move the optimum to first order (the envelope theorem), so these
        few directions give the whole first-order variance of the objective.
        """
        n = self.factor.shape[1]
        if at is None:
            return [(f"direction {k}", z) for k, z in enumerate(np.eye(n))]
        awa = np.atleast_1d(np.asarray(at["awa_deg"], float))
        out = [(f"parameter direction {k}", z) for k, z in enumerate(np.eye(n)[:self._columns[1]])]
        where = ", ".join(repr(float(a)) for a in awa)
        for i, (c, _) in enumerate(self.curves):
            sp = self._splines[c]
            rows = numerics.TensorBSpline(sp.knots, sp.degrees, self._curve_factors[c]).evaluate(awa[:, None])
            for k, d in enumerate(local_directions(rows)):
                z = np.zeros(n)
                z[self._columns[i + 1]:self._columns[i + 2]] = d
                out.append((f"{c} at AWA {where} deg, direction {k}", z))
        return out

    def apply(self, doc: dict, delta: np.ndarray) -> dict:
        out = copy.deepcopy(doc)
        for name, d in zip(self.names, delta):
            block, key = _AERO_SLOTS[name]
            out[block][key] = float(out[block][key]) + float(d)
        i = len(self.names)
        for c, n in self.curves:
            coef = np.asarray(out["curves"][c]["coefficients"], float) + delta[i:i + n]
            out["curves"][c]["coefficients"] = coef.tolist()
            i += n
        return out


class _Hull:
    """Parameters of a hull document: the spline coefficients of ``ln(R / q)``, with the stored factor
    ``std.spline`` (one output per column of ``F``, ``Cov c = F F^T``)."""

    def __init__(self, doc: Mapping):
        std = numerics.TensorBSpline.from_dict(doc["std"]["spline"])
        self._std = std
        self.factor = std.coefficients.reshape(-1, std.coefficients.shape[-1])

    def directions(self, at=None) -> list[tuple[str, np.ndarray]]:
        """Every column of ``F``; with ``at`` (``{"u_mps": ..., "buoyancy_m3": ...}`` of the wet hulls),
        the directions that move the surface there (:func:`local_directions`). The surface's
        input is ``ln buoyancy``, clipped to the grid as the reader does for its std."""
        n = self.factor.shape[1]
        if at is None:
            return [(f"direction {k}", z) for k, z in enumerate(np.eye(n))]
        xy = np.column_stack([np.atleast_1d(np.asarray(at["u_mps"], float)),
                              np.log(np.atleast_1d(np.asarray(at["buoyancy_m3"], float)))])
        lo = np.array([k[0] for k in self._std.knots])
        hi = np.array([k[-1] for k in self._std.knots])
        rows = self._std.evaluate(np.clip(xy, lo, hi))
        where = "; ".join(f"{float(u)!r} m/s, {float(np.exp(w))!r} m3" for u, w in xy)
        return [(f"at {where}, direction {k}", z) for k, z in enumerate(local_directions(rows))]

    def apply(self, doc: dict, delta: np.ndarray) -> dict:
        out = copy.deepcopy(doc)
        out["spline"]["coefficients"] = (np.asarray(out["spline"]["coefficients"], float) + delta).tolist()
        return out


#: Model family -> its parameter view (the registry :func:`uncertain_models` reads).
FAMILIES = {"foil": _Foil, "aero": _Aero, "hull": _Hull}


def _has_uncertainty(doc: Mapping) -> bool:
    kind = doc.get("kind")
    if kind == "foil":
        return all("covariance" in q for q in doc.get("quantities", {}).values())
    if kind == "hull":
        return doc.get("normalization", {}).get("kind") == "log-drag-area" and "std" in doc
    return kind == "aero" and "uncertainty" in doc


def uncertain_models(pack: Pack, keys=None) -> dict:
    """``{key: view}`` of the pack's models that store their uncertainty (``keys``: only those).

    A view has ``factor`` (parameters x directions, ``G G^T`` the covariance)
    and ``apply(doc, delta)`` (a new document with the parameters moved by ``delta``).
    """
    out = {}
    for key in (pack.models if keys is None else keys):
        doc = pack.document(key)
        family = key.split("/")[0]
        if family in FAMILIES and _has_uncertainty(doc):
            out[key] = FAMILIES[family](doc)
    return out


class SampledPack(Pack):
    """A pack with some model documents replaced in memory (a draw, or a step along a direction).

    Everything else (metadata, tables, QA, the other models) is the base
    pack's; ``sha256`` is the base's, and ``perturbed`` names the keys replaced.
    """

    def __init__(self, base: Pack, documents: Mapping[str, dict]):
        files = dict(base._files)
        for key, doc in documents.items():
            files[base._index[key]["file"]] = json.dumps(doc, sort_keys=True).encode()
        super().__init__(files, base._where)
        self.perturbed = tuple(sorted(documents))


def perturbed_pack(pack: Pack, changes: Mapping[str, np.ndarray], views: Mapping | None = None) -> SampledPack:
    """The pack with model ``key``'s parameters moved by ``views[key].factor @ changes[key]``."""
    views = uncertain_models(pack, list(changes)) if views is None else views
    docs = {k: views[k].apply(pack.document(k), views[k].factor @ np.asarray(z, float)) for k, z in changes.items()}
    return SampledPack(pack, docs)


def sample_packs(pack: Pack, *, samples: int, seed: int, keys=None) -> list[SampledPack]:
    """``samples`` packs with every uncertain model drawn from its stored covariance.

    Seeded (``numpy.random.default_rng(seed)``), models in key order: the same
    seed gives the same draws. ``keys`` restricts the models drawn (others stay nominal).
    """
    views = uncertain_models(pack, keys)
    rng = np.random.default_rng(seed)
    return [perturbed_pack(pack, {k: rng.standard_normal(v.factor.shape[1]) for k, v in sorted(views.items())},
                           views) for _ in range(samples)]


__all__ = ["FAMILIES", "SampledPack", "perturbed_pack", "sample_packs", "uncertain_models"]
