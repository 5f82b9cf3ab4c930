"""Designs for the VMG targets: the foil CFD cases that most reduce the variance of the optimal VMGs.

``coefpack design PACK --model foil/daggerboard --runs 8 --for vmg --boat B.toml``
weighs the foil's coefficients by what they do on the water. The VPP's
linearized bands give, for every VMG optimum ``j`` (per TWS, upwind and
downwind), the gradient ``g_j`` of the optimal VMG by the foil's parameters
(central differences of the re-solved optimum along the stored covariance's
directions, ``vpp/bands.py``; the envelope theorem makes that the whole first
order, Milgrom & Segal 2002, Theorem 1). The criterion is their summed
variance after the new runs,

    sum_j g_j^T C_new g_j = sum_q tr(R_q M_q(w)^-1 R_q^T),  R_q = G_q L_q,

``G_q`` the gradients by force area ``q``'s parameters and ``C_q = L_q L_q^T``
(the three areas are fitted separately: their variances add). Minimizing it
is an A/c-optimal design (Boyd & Vandenberghe 2004, sec. 7.5.2), convex in
the relaxation through cvxpy's ``matrix_frac``
(:class:`~.criteria.ACriterion` with ``pooled``).

The pipeline never imports the VPP (docs/architecture.md): the gradients come
through the hook ``"design.vmg_sensitivities"`` that the VPP's CLI plugin
registers (``coefpack/hooks.py``), as ``coefpack diff --boat`` gets its VMG
change.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coefpack.hooks import hook

from ..errors import CoefpackError
from . import DEFAULT_TWS_KTS
from .criteria import ACriterion, augment, check_runs
from .foil import FOIL_INPUTS, foil_candidates, foil_information, whitening

HOOK = "design.vmg_sensitivities"


def vmg_information(foil, candidates: np.ndarray, *, parameters, gradient_kts: np.ndarray) -> ACriterion:
    """The pooled A-criterion of the VMG targets' variance for new cases of ``foil``.

    ``parameters`` names the columns of ``gradient_kts`` (one row per VMG
    optimum, kts per unit of each parameter).
    """
    base = foil_information(foil, candidates)
    column = {name: i for i, name in enumerate(parameters)}
    grad = np.atleast_2d(np.asarray(gradient_kts, float))
    rows = []
    for key in base.quantities:
        names, cov = foil.covariance(key)
        missing = [n for n in names if n not in column]
        if missing:
            raise CoefpackError(f"design --for vmg: the VPP's sensitivities lack {', '.join(missing)} of {key}")
        rows.append(grad[:, [column[n] for n in names]] @ whitening(cov))
    return ACriterion(base.quantities, base.z, tuple(rows), pooled=True)


def design_foil_for_vmg(pack, *, name: str, runs: int, boat: Path, tws_kts=DEFAULT_TWS_KTS,
                        candidates: np.ndarray | None = None):
    """The ``runs`` CFD cases of foil ``name`` that most reduce the summed variance of the VMG optima."""
    sens = hook(HOOK, needed_for="design --for vmg")(pack, boat, list(tws_kts), f"foil/{name}")
    if not sens["optima"]:
        raise CoefpackError(f"design --for vmg: no feasible VMG optimum at TWS {list(tws_kts)} kts for {boat}")
    foil = pack.foil(name)
    candidates = foil_candidates(pack, name=name, candidates=candidates)
    check_runs(runs, candidates.shape[0])
    info = vmg_information(foil, candidates, parameters=sens["parameters"], gradient_kts=sens["gradient_kts"])
    design = augment(model=f"foil/{name}", info=info, candidates=candidates, scaled=foil.validity.scale(candidates),
                     inputs=FOIL_INPUTS, runs=runs)
    before = float(sum(np.sum(r * r) for r in info.r))
    return design, {"optima": sens["optima"], "vmg_variance_before_kts2": before,
                    "vmg_sd_before_kts": [float(np.sqrt(sum(np.sum(r[j] ** 2) for r in info.r)))
                                          for j in range(len(sens["optima"]))]}
