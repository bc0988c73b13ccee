"""The initial state : no overlaps up to phi = 0.5, Maxwellian
velocities and spins at exactly the requested temperatures, zero total momentum.

Positions start on an FCC lattice with more sites than spheres (random vacancies), each site
jittered by less than half the gap so nothing overlaps, and are then melted by a few elastic
smooth collisions per particle (``melt``) so the start has the equilibrium hard-sphere fluid
structure that Enskog's g(a) assumes. Velocities and spins are drawn afterwards. All random
numbers come from one ``numpy.random.Generator`` seeded by the scene.
"""

from __future__ import annotations

import math

import numpy as np

from .theory import box_length

FCC_BASIS = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]])
MIN_GAP = 1.001  # nearest-neighbour lattice distance at least 1.001 diameters
ROOMY_GAP = 1.1  # ... and at least 1.1 where a lattice with enough sites allows it


def lattice_cells(n: int, packing_fraction: float) -> int | None:
    """FCC cells per box edge for the start, or None if no lattice fits: 4 m^3 >= n sites,
    about twice n where there is room (random vacancies), nearest neighbours ROOMY_GAP apart
    where that leaves enough sites, else at least MIN_GAP (near phi = 0.5 only n close to
    4 m^3 = 256, 500, 864, ... fits).

    More sites than that in a dense box would put neighbours almost in contact: a lattice at
    phi = 0.45 with twice n sites has gaps of 0.0015 diameters, and the melt hardly moves such
    spheres (its collision rate stayed 35 times Enskog's after 27 collisions per particle).
    """
    L = box_length(n, packing_fraction)
    m_min = math.ceil((n / 4.0) ** (1.0 / 3.0) - 1e-9)
    m_max = math.floor(L / (math.sqrt(2.0) * MIN_GAP))
    if m_min > m_max:
        return None
    m_roomy = math.floor(L / (math.sqrt(2.0) * ROOMY_GAP))
    return max(m_min, min(m_max, m_roomy, round((2.0 * n / 4.0) ** (1.0 / 3.0))))


def lattice_positions(n: int, packing_fraction: float, rng: np.random.Generator) -> np.ndarray:
    """n non-overlapping unit-sphere centres in [0, L)^3 (see the module docstring)."""
    L = box_length(n, packing_fraction)
    m = lattice_cells(n, packing_fraction)
    if m is None:
        raise ValueError(f"packing fraction {packing_fraction:g} too high for an FCC start with n = {n}")
    cells = np.stack(np.meshgrid(*(np.arange(m),) * 3, indexing="ij"), axis=-1).reshape(-1, 1, 3)
    sites = ((cells + FCC_BASIS) * (L / m)).reshape(-1, 3)
    chosen = sites[rng.choice(len(sites), size=n, replace=False)]
    gap = L / m / math.sqrt(2.0) - 1.0
    jitter = rng.uniform(-1.0, 1.0, size=(n, 3)) * (0.999 * gap / (2.0 * math.sqrt(3.0)))
    return spatial_order(np.mod(chosen + jitter, L), L)


def spatial_order(position: np.ndarray, box_length: float, cells: int = 16) -> np.ndarray:
    """The same points renumbered cell by cell (z-y-x order) so neighbours sit close in memory."""
    g = np.minimum((position / box_length * cells).astype(np.int64), cells - 1)
    key = (g[:, 2] * cells + g[:, 1]) * cells + g[:, 0]
    return position[np.argsort(key, kind="stable")]


def maxwellian(n: int, temperature: float, rng: np.random.Generator, zero_mean: bool = True,
               moment_of_inertia: float = 1.0) -> np.ndarray:
    """n vectors with I <x^2> / 3 = temperature exactly (and zero mean if asked)."""
    x = rng.standard_normal((n, 3))
    if zero_mean:
        x -= x.mean(axis=0)
    if temperature == 0.0:
        return np.zeros((n, 3))
    current = moment_of_inertia * np.sum(x * x) / (3.0 * n)
    return x * math.sqrt(temperature / current)


def melt_collisions(scene) -> float:
    """Collisions per particle of melting: the scene's value, else max(3, 60 phi).

    Dense starts need time for their structure to relax: after a melt of 3 collisions per
    particle the collision rate of an elastic gas at phi = 0.45 (N = 10^4) is 16 % below
    Enskog's over the next 4 and within 2 % only after 12 more; after the default melt (27)
    it is within 2 % from the start. Dilute starts are relaxed after 3 (``granular
    validate``, section enskog, measures the rate after the default melt).
    """
    given = scene.initial.melt_collisions_per_particle
    return given if given is not None else max(3.0, 60.0 * scene.system.packing_fraction)


def make_initial_state(scene, orientation: bool = False):
    """The scene's start: lattice, melted by elastic smooth EDMD, then fresh Maxwellian
    velocities and spins at exactly T(0) and R(0) (see the module docstring).

    Needs Taichi initialised. Returns a :class:`granular.state.State`.
    """
    from .collision import RuleFlags
    from .engines.edmd import EventDrivenEngine
    from .state import State

    s, init = scene.system, scene.initial
    rng = np.random.default_rng(s.seed)
    L = box_length(s.n, s.packing_fraction)
    position = lattice_positions(s.n, s.packing_fraction, rng)
    melt_velocity = maxwellian(s.n, 1.0, rng)
    melt_amount = melt_collisions(scene)
    if melt_amount > 0:
        state = State.from_numpy(position, melt_velocity, np.zeros((s.n, 3)), L, s.inertia_factor)
        melt = EventDrivenEngine(state, RuleFlags(rough=False, friction=False, tc=False),
                                 normal_restitution=1.0, tangential_restitution=-1.0,
                                 friction=None, tc=None)
        melt.advance(until_collisions=math.ceil(melt_amount * s.n / 2))
        position = state.wrapped_position()
    inertia = s.inertia_factor / 4.0
    velocity = maxwellian(s.n, init.temperature_translational, rng)
    spin = maxwellian(s.n, init.temperature_rotational, rng, zero_mean=False, moment_of_inertia=inertia)
    return State.from_numpy(position, velocity, spin, L, s.inertia_factor, orientation=orientation)
