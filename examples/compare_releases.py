"""Did anything change between two packs beyond numerical noise? Compare two releases by value.

    python examples/compare_releases.py fits/releases/nacra17-demo/1.0.0 fits/nacra17-demo

The reproducibility policy's comparison (docs/reproducibility.md): every number
of every model document and table within ``atol + rtol * max(|a|, |b|)``;
what moved beyond it is listed, largest first, with the coefficient's standard
error where the pack has one. The same verdict as ``coefpack diff A B``.
"""

from __future__ import annotations

import sys

from coefpack import load_pack
from coefpack.pipeline.reproducibility import compare_packs, relative_change


def main(path_a: str, path_b: str) -> int:
    a, b = load_pack(path_a), load_pack(path_b)
    print(f"{a.campaign} {a.version} ({a.sha256[:12]}) -> {b.campaign} {b.version} ({b.sha256[:12]})")
    found = compare_packs(a.files, b.files)
    print(found.verdict())
    numbers = [(w, x, y) for w, x, y in found.differences
               if isinstance(x, (int, float)) and isinstance(y, (int, float)) and not isinstance(x, bool)]
    for where, x, y in sorted(numbers, key=lambda d: -relative_change(d[1], d[2]))[:10]:
        print(f"  {where}: {x:.6g} -> {y:.6g} ({relative_change(x, y):.1e} relative)")
    other = len(found.differences) - len(numbers)
    if other:
        print(f"  and {other} structural change(s) (files, keys or texts)")
    return 0 if found.same else 3


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
