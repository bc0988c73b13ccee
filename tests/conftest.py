"""Taichi is initialised once per test session (CPU, f64), as the program does."""

import pytest

from granular.run import init_taichi
from granular.scene import load_scene_text


@pytest.fixture(scope="session", autouse=True)
def taichi_cpu():
    init_taichi("cpu")


def scene_text(n=300, phi=0.1, e=0.9, beta=0.0, k=0.4, seed=1, T=1.0, R=1.0, until="until_collisions_per_particle = 5.0",
               extra="", melt=3.0):
    return f"""
[system]
n = {n}
packing_fraction = {phi}
inertia_factor = {k}
seed = {seed}
[collision]
normal_restitution = {e}
tangential_restitution = {beta}
{extra}
[initial]
temperature_translational = {T}
temperature_rotational = {R}
melt_collisions_per_particle = {melt}
[run]
{until}
"""


def make_scene(name="t", overrides=(), **kwargs):
    """A small checked scene; keyword arguments as in :func:`scene_text`."""
    return load_scene_text(scene_text(**kwargs), name, overrides)
