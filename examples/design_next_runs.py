"""Which CFD runs should the team pay for next? A D-optimal design for one foil.

    python examples/design_next_runs.py fits/nacra17-demo daggerboard 8

Prints the cases that most shrink the uncertainty of the foil's regression
(seed 000 eq. 18-20) and how much they would shrink it, beside random and
space-filling choices of as many runs (docs/uncertainty.md). The same as
``coefpack design PACK --model foil/NAME --runs N --out FILE``.
"""

from __future__ import annotations

import sys

from coefpack import load_pack
from coefpack.pipeline.design import FOIL_INPUTS, design_foil


def main(pack_path: str, foil: str, runs: int) -> None:
    design = design_foil(load_pack(pack_path), name=foil, runs=runs)
    print(f"{runs} new runs for foil/{foil}, from {design.candidates.shape[0]} candidates:")
    print("  " + "  ".join(f"{n:>10s}" for n in FOIL_INPUTS))
    for row in design.cases():
        print("  " + "  ".join(f"{v:10g}" for v in row))
    print(f"covariance reduction: designed {design.designed['overall']:.1%}, "
          f"random {design.random_mean:.1%} +- {design.random_std:.1%}, grid {design.grid['overall']:.1%}")


if __name__ == "__main__":
    args = sys.argv[1:] + ["fits/nacra17-demo", "daggerboard", "8"][len(sys.argv) - 1:]
    main(args[0], args[1], int(args[2]))
