"""Studies: many runs and what they show. Each is a plan of runs (jobs), a way to run one job
(on Dask workers through :mod:`.runner`, or in this process), a record per job kept for
``--resume``, and a report: ``sweep`` (a grid of scene values), ``validation`` (the theory
against the exact dynamics), ``stress`` (the hardest corners), ``bench`` (speed) and
``tradeoff`` (run time against error). docs/design.md, "Layers", places them."""
