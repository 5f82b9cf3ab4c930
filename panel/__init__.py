"""coefpack's vortex-lattice solver for sail plans (import as ``coefpack.panel``)."""

if __name__ == "panel":  # imported by its bare name from the repository root: HoloViz Panel's name
    from coefpack._shadow import hand_over

    hand_over(__name__, __file__)
