"""The off-screen renderer: Taichi kernels that splat and shade spheres, captions, movies.

Modules: ``settings`` (the ``[render]`` scene section; no Taichi), ``camera`` and ``colour``
(NumPy), ``kernels`` and ``renderer`` (Taichi), ``caption`` (Pillow), ``movie`` (ffmpeg),
``observer`` (frames during a run), ``rerender`` (``granular render SNAPSHOT_FILE``).
Importing this package imports neither Taichi nor the kernels.
"""
