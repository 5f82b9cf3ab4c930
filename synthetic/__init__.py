"""Seeded generator of the synthetic demo campaign ``raw_data/nacra17-demo/``.

* :mod:`coefpack.synthetic.nacra17`: the physical models (sails, foils, hull,
  sail plan) with Nacra 17 proportions, seed 000;
* :mod:`coefpack.synthetic.ac75`: the AC75-style trim-sweep model, seed 001;
* :mod:`coefpack.synthetic.write`: deterministic writers, ``generate(out_dir)``;
* :mod:`coefpack.synthetic.campaign_toml`: the campaign file, from the models' constants;
* :mod:`coefpack.synthetic.files`: the formatting that makes regenerations byte-identical.

Regenerate byte-identically with ``python -m coefpack.synthetic raw_data/nacra17-demo``.

References
----------
* seed 000: University of Applied Sciences Kiel (the seed's text names no authors), "VPP-Driven Sail
    and Foil Trim Optimization for the Olympic NACRA 17 Foiling Catamaran", c. 2024.
* seed 001: Hamburg University of Technology, panMARE group (the seed's text names no authors),
    "AC75 Aerodynamic Performance Prediction via BEM", c. 2024.
"""

from .write import generate

__all__ = ["generate"]
