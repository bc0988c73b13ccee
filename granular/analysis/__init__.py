"""The clustering analysis of a gas's state (docs/clustering.md), one idea per module:
:mod:`.structure_factor` S(k), :mod:`.fields` coarse-grained fields and thermal temperatures,
:mod:`.modes` the hydrodynamic modes at the smallest k, :mod:`.clusters` cluster statistics,
:mod:`.distributions` scaled velocity and spin distributions beside the Sonine theory,
:mod:`.percus_yevick` the elastic fluid's S(k) in theory, :mod:`.frame` all of one frame,
:mod:`.output` the ``analysis.h5`` file, :mod:`.command` ``granular analyse``.

Importing the package imports none of them (a scene's ``[analysis]`` is parsed by
:mod:`.settings` alone)."""
