"""Keep the repository's folders from shadowing same-named installed packages.

The repository root holds ``panel/`` (our vortex-lattice solver, installed as
``coefpack.panel``). Python puts the working directory first on ``sys.path``, so
``import panel`` run from the repository root would find that folder instead of
HoloViz Panel. Each such folder's ``__init__`` calls :func:`hand_over` when it is
imported under its bare name: the installed package of that name is loaded in
its place, or a clear ImportError says what happened.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys


def hand_over(name: str, init_file: str) -> None:
    folder_parent = os.path.dirname(os.path.dirname(os.path.abspath(init_file)))
    search = [p for p in sys.path if os.path.abspath(p or os.curdir) != folder_parent]
    spec = importlib.machinery.PathFinder.find_spec(name, search)
    if spec is None or spec.loader is None:
        raise ImportError(
            f"'{name}' resolved to the coefpack repository folder {os.path.dirname(init_file)} because the "
            f"repository root is on sys.path; coefpack's module is 'coefpack.{name}', and no installed "
            f"package named '{name}' was found", name=name)
    module = importlib.util.module_from_spec(spec)
    # The import system returns sys.modules[name] after this module finishes
    # executing, so replacing the entry hands the importer the real package.
    sys.modules[name] = module
    spec.loader.exec_module(module)
