"""Driven gases for validation and tests: runs heated by the white-noise thermostat, sampled in
memory, and their steady state and relaxation set against the theory (docs/model.md, the
driven gas)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import cumulants, theory
from ..observers.base import Observer
from ..triggers import EveryCollisions, EveryTime

SAMPLED = ("time", "collisions_per_particle", "temperature_translational", "temperature_rotational",
           "cumulant_a20", "cumulant_a02", "cumulant_a11", "spin_velocity_alignment")


def strength_for(normal_restitution: float, tangential_restitution: float, inertia_factor: float,
                 packing_fraction: float, temperature: float = 1.0) -> float:
    """The xi^2 whose Maxwellian steady state (velocities kicked only) has T = ``temperature``."""
    co = theory.coefficients(normal_restitution, tangential_restitution, inertia_factor, packing_fraction)
    return co.G * (co.A - co.B * co.B / co.C) * temperature ** 1.5


def driven_scene_text(kind: str, n: int, normal_restitution: float, tangential_restitution: float,
                      packing_fraction: float, strength: float, T0: float, R0: float, until_time: float,
                      seed: int = 1, inertia_factor: float = 0.4, interval: float | None = None,
                      spins: bool = False) -> str:
    """The TOML of a driven run (no melt: a dilute start is its own melt in a few collisions)."""
    from ..scene import scene_text

    forcing = f"[forcing]\nstrength = {strength!r}\nspins = {'true' if spins else 'false'}\n"
    if interval is not None:
        forcing += f"interval = {interval!r}\n"
    return (scene_text(n, packing_fraction, normal_restitution, tangential_restitution, k=inertia_factor,
                       seed=seed, T=T0, R=R0, until=f"until_time = {until_time!r}")
            + f'[engine]\nkind = "{kind}"\n' + forcing)


class Samples(Observer):
    """Keeps the observables of :data:`SAMPLED` at every firing of its trigger, in memory."""

    needs_state = False
    checkpointed = False

    def __init__(self, trigger):
        self.trigger = trigger
        self.rows: list[tuple] = []

    def observe(self, sim) -> None:
        obs = sim.observables()
        self.rows.append(tuple(float(obs.get(k, math.nan)) for k in SAMPLED))

    def table(self) -> dict[str, np.ndarray]:
        data = np.array(self.rows, dtype=float).reshape(-1, len(SAMPLED))
        return {k: data[:, i] for i, k in enumerate(SAMPLED)}


def run_sampled(text: str, every_collisions: float | None = None, every_time: float | None = None,
                name: str = "driven") -> tuple[dict[str, np.ndarray], object]:
    """Run a scene's TOML (Taichi initialised) with a :class:`Samples` observer every so many
    collisions per particle or every so much time; returns (samples, the simulation)."""
    from ..run import build_simulation
    from ..scene import load_scene_text

    scene = load_scene_text(text, name)
    sim = build_simulation(scene, None)
    trigger = EveryCollisions(every_collisions) if every_collisions is not None else EveryTime(every_time)
    samples = Samples(trigger)
    sim.observers.append(samples)
    sim.run()
    return samples.table(), sim


@dataclass(frozen=True)
class Steady:
    """Time averages over the steady part of a driven run, with standard errors from batch
    means (``batches`` of equal length): T, R/T and the cumulants."""

    temperature: float
    temperature_error: float
    ratio: float
    ratio_error: float
    a20: float
    a11: float
    sonine_b: float
    batches: int


def batch_means(values: np.ndarray, batches: int) -> tuple[float, float]:
    """Mean and the standard error of the mean from ``batches`` batch means."""
    parts = np.array_split(np.asarray(values, dtype=float), batches)
    means = np.array([p.mean() for p in parts])
    return float(means.mean()), float(means.std(ddof=1) / math.sqrt(batches))


def steady(samples: dict[str, np.ndarray], warmup_collisions: float, batches: int = 10) -> Steady:
    """:class:`Steady` of the samples after ``warmup_collisions`` collisions per particle."""
    keep = samples["collisions_per_particle"] >= warmup_collisions
    T = samples["temperature_translational"][keep]
    R = samples["temperature_rotational"][keep]
    t_mean, t_err = batch_means(T, batches)
    r_mean, r_err = batch_means(R / T, batches)
    a20 = float(np.nanmean(samples["cumulant_a20"][keep]))
    a11 = float(np.nanmean(samples["cumulant_a11"][keep]))
    b = float(np.nanmean(cumulants.sonine_b(samples["cumulant_a11"][keep],
                                            samples["spin_velocity_alignment"][keep])))
    return Steady(t_mean, t_err, r_mean, r_err, a20, a11, b, batches)


def steady_theory(normal_restitution: float, tangential_restitution: float, inertia_factor: float,
                  packing_fraction: float, strength: float, measured: Steady | None = None) -> dict:
    """The Maxwellian (T, R/T) of the driven steady state and, given a measured steady state,
    the first Sonine values from its cumulants."""
    args = (normal_restitution, tangential_restitution, inertia_factor)
    T, R = theory.driven_steady_state(*args, packing_fraction, strength)
    out = {"temperature": T, "ratio": R / T}
    if measured is not None:
        c = dict(cumulant_a20=measured.a20, cumulant_a11=measured.a11, sonine_b=measured.sonine_b)
        Ts, Rs = theory.driven_steady_state(*args, packing_fraction, strength, **c)
        out.update(temperature_sonine=Ts, ratio_sonine=Rs / Ts)
    return out
