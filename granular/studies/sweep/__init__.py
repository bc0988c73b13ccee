"""``granular sweep``: every combination of a grid of scene values, one run each (docs/sweeps.md).

:mod:`.spec` reads and checks the sweep file and builds every point's scene before anything
runs; :mod:`.run` runs the points through :class:`granular.studies.runner.Runner`, each as ``granular
run`` would, into ``OUT/runs/<id>/``; :mod:`.table` writes ``results.csv``,
``results.parquet`` and the optional plot.
"""
