"""granular: inelastic rough hard spheres after Huthmann & Zippelius, PRE 56, R6275 (1997).

See ``docs/model.md`` for the model; the package layout follows ``docs/design.md``.
"""

__version__ = "0.1.0"
