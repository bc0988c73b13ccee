"""granular: inelastic rough hard spheres after Huthmann & Zippelius, PRE 56, R6275 (1997).

See ``shared/physics.md`` for the model; the package layout follows ``shared/design.md``.
"""

__version__ = "0.1.0"
