"""The compact VPP that consumes coefficient packs (seed 000 sec. 4.5, 8-9; docs/vpp.md).

* :func:`coefpack.vpp.boat.load_boat` -- the boat file (TOML);
* :func:`coefpack.vpp.models.models_from_pack` -- a pack's models, read through ``load_pack``;
* :func:`coefpack.vpp.solve.solve` -- one condition: equilibrium and trim optimization;
* :func:`coefpack.vpp.polar.polar` -- polars and VMG over many conditions, in parallel;
* :func:`coefpack.vpp.compare.vmg_change` -- the change in optimal VMG between two packs;
* ``coefpack vpp`` (:mod:`coefpack.vpp.cli`) -- tables and plots.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
"""
