"""A simulation is a state, an engine and observers fired by triggers (HOOMD-style).

Order of one pass of :meth:`Simulation.run`:

1. ask the run for its next stop and every trigger for its next firing. Observers that need
   the spheres' positions (snapshots, frames: ``needs_state``) make the engine stop there;
   the others (the energy log, the progress bar) only read velocities and spins, so their
   firings in time are handed to the engine as observation times, read on the way without
   stopping the dynamics, and their firings in collisions are stops that leave the spheres
   where they are;
2. ``engine.advance`` to the earliest stop, returning a reading at each observation time;
   the engine rescales velocities itself when the gas has cooled by ``rescale_factor`` (exact,
   docs/model.md, collisions as the clock);
3. the readings go to the observers due at them, in order;
4. stop when a ``[run]`` criterion is met (``until_temperature_ratio`` is checked at every
   stop, so it is met to within one interval of ``[log] every_collisions_per_particle``);
5. every observer whose trigger is due at the stop observes it, the spheres synchronised
   first if one of them needs positions (all observers at the start and at the end).

``wall_seconds`` counts the engine's time only, not the observers'.
"""

from __future__ import annotations

import copy
import math
import time as wallclock
from dataclasses import dataclass, field

from . import theory
from .engines.base import Engine
from .observers.base import Observer
from .scene import Scene
from .state import State

# at most this many observation times are handed to the engine at once (the last becomes a stop)
MAX_READINGS = 256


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
        """Physical observables at the current point (a stop or a reading), computed once."""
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

    def _next_stop(self) -> tuple[float, float, list[float]]:
        """(time, collisions per particle) of the next stop, and the observation times before it."""
        t_stop, s_stop = self._stop_point()
        readers = []
        for obs in self.observers:
            t_next, s_next = obs.trigger.pending()
            s_stop = min(s_stop, s_next)
            if obs.needs_state:
                t_stop = min(t_stop, t_next)
            else:
                readers.append(obs)
        s_now = self.engine.collisions_per_particle
        times: set[float] = set()
        for obs in readers:  # the readers' coming firings in time, from a copy of each trigger
            trigger = copy.deepcopy(obs.trigger)
            for _ in range(MAX_READINGS):
                t_next = trigger.pending()[0]
                if not t_next < t_stop:
                    break
                times.add(t_next)
                trigger.passed(t_next, s_now)
        ordered = sorted(times)[:MAX_READINGS]
        if len(ordered) == MAX_READINGS:  # more may follow: stop at the last one
            t_stop = ordered.pop()
        return t_stop, s_stop, ordered

    def _notify(self, now: float, s: float, force: bool = False, readers_only: bool = False) -> None:
        """The observers due at (now, s) observe it; positions are published first if one of
        them needs them (never at a reading, which only the readers see)."""
        due = [obs for obs in self.observers
               if (force or obs.trigger.due(now, s)) and not (readers_only and obs.needs_state)]
        if any(obs.needs_state for obs in due):
            self.engine.synchronise()
        for obs in due:
            obs.observe(self)
            obs.trigger.passed(now, s)

    def _notify_stop(self, force: bool = False) -> None:
        self._notify(self.engine.time, self.engine.collisions_per_particle, force=force)

    def run(self) -> None:
        """Run to the scene's stop; observers see t = 0 and the final state too. The state is
        synchronised when this returns."""
        self._observables = None
        self.initial_temperatures = self.engine.temperatures()
        self._notify_stop(force=True)
        start = wallclock.perf_counter()
        try:
            while True:
                t_stop, s_stop, times = self._next_stop()
                until_collisions = math.ceil(s_stop * self.n / 2 - 1e-9) if math.isfinite(s_stop) else math.inf
                readings = self.engine.advance(until_time=t_stop, until_collisions=until_collisions,
                                               observe_times=times, sync=False)
                self.wall_seconds += wallclock.perf_counter() - start
                for reading in readings:
                    self._observables = reading
                    self._notify(reading["time"], reading["collisions_per_particle"], readers_only=True)
                self._observables = None
                reason = self._finished()
                if reason:
                    self.stop_reason = reason
                    self.engine.synchronise()
                    self._notify_stop(force=True)
                    return
                self._notify_stop()
                start = wallclock.perf_counter()
        finally:
            for obs in self.observers:
                obs.close()
