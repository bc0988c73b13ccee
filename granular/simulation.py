"""A simulation is a state, an engine and observers fired by triggers (HOOMD-style).

Order of one pass of :meth:`Simulation.run`:

1. ask every trigger for its next firing, and the run for its stop;
2. ``engine.advance`` to the earliest of them (in time or in collisions); the engine leaves
   every sphere synchronised, and rescales velocities itself when the gas has cooled by
   ``rescale_factor`` (exact, docs/model.md, collisions as the clock);
3. stop when a ``[run]`` criterion is met (``until_temperature_ratio`` is checked at every
   observation point, so it is met to within one observation interval);
4. every observer whose trigger is due observes the synchronised state (all of them at the
   start and at the stop).

``wall_seconds`` counts the engine's time only, not the observers'.
"""

from __future__ import annotations

import math
import time as wallclock
from dataclasses import dataclass, field

from . import theory
from .engines.base import Engine
from .observers.base import Observer
from .scene import Scene
from .state import State


@dataclass
class Simulation:
    scene: Scene
    state: State
    engine: Engine
    observers: list[Observer] = field(default_factory=list)
    wall_seconds: float = 0.0
    stop_reason: str = ""
    initial_temperatures: tuple[float, float] = (math.nan, math.nan)
    _observables: dict | None = None

    @property
    def n(self) -> int:
        return self.state.n

    @property
    def ratio_theory(self) -> float:
        c, k = self.scene.collision, self.scene.system.inertia_factor
        return theory.asymptotic_ratio(c.normal_restitution, c.tangential_restitution, k)

    def observables(self) -> dict:
        """Physical observables at the current point, computed once per point."""
        if self._observables is None:
            self._observables = self.engine.observables()
        return self._observables

    def _limits(self) -> tuple[float, float]:
        """``[run] until_time`` and ``until_collisions_per_particle`` (inf where absent)."""
        r = self.scene.run
        t = r.until_time if r.until_time is not None else math.inf
        s = r.until_collisions_per_particle if r.until_collisions_per_particle is not None else math.inf
        return t, s

    def _stop_point(self) -> tuple[float, float]:
        """The next point at which the run must stop, or look whether it has to: the ``[run]``
        limits, and for ``until_temperature_ratio`` the next whole interval of
        ``[log] every_collisions_per_particle`` (so the ratio is checked with or without
        observers)."""
        r = self.scene.run
        t, s = self._limits()
        if r.until_temperature_ratio is not None:
            every = self.scene.log.every_collisions_per_particle
            s = min(s, (math.floor(self.engine.collisions_per_particle / every + 1e-9) + 1) * every)
        return t, s

    def _finished(self) -> str:
        r = self.scene.run
        obs = self.observables()
        t_stop, s_stop = self._limits()
        if obs["time"] >= t_stop * (1 - 1e-12):
            return "until_time"
        if obs["collisions_per_particle"] >= s_stop * (1 - 1e-12):
            return "until_collisions_per_particle"
        if (r.until_temperature_ratio is not None
                and obs["temperature_translational"] <= r.until_temperature_ratio * self.initial_temperatures[0]):
            return "until_temperature_ratio"
        return ""

    def _notify(self, force: bool = False) -> None:
        now, s = self.engine.time, self.engine.collisions_per_particle
        for obs in self.observers:
            if force or obs.trigger.due(now, s):
                obs.observe(self)
                obs.trigger.passed(now, s)

    def run(self) -> None:
        """Run to the scene's stop; observers see t = 0 and the final state too."""
        self._observables = None
        self.initial_temperatures = self.engine.temperatures()
        self._notify(force=True)
        start = wallclock.perf_counter()
        try:
            while True:
                t_stop, s_stop = self._stop_point()
                for obs in self.observers:
                    t_next, s_next = obs.trigger.pending()
                    t_stop, s_stop = min(t_stop, t_next), min(s_stop, s_next)
                until_collisions = math.ceil(s_stop * self.n / 2 - 1e-9) if math.isfinite(s_stop) else math.inf
                self.engine.advance(until_time=t_stop, until_collisions=until_collisions)
                self._observables = None
                reason = self._finished()
                if reason:
                    self.stop_reason = reason
                    self.wall_seconds += wallclock.perf_counter() - start
                    self._notify(force=True)
                    return
                self.wall_seconds += wallclock.perf_counter() - start
                self._notify()
                start = wallclock.perf_counter()
        finally:
            for obs in self.observers:
                obs.close()
