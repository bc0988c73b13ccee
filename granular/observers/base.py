"""The observer interface (see the package docstring)."""

from __future__ import annotations

import typing

from ..triggers import Trigger

if typing.TYPE_CHECKING:
    from ..simulation import Simulation


class Observer:
    """Acts when ``trigger`` fires. ``observe`` sees ``sim.observables()`` at the firing and,
    when ``needs_state`` is true, every particle synchronised in ``sim.state``.

    An observer with ``needs_state = False`` reads only the observables (velocities and spins:
    the energy log); its firings in time are then taken by the engine on the way, without
    stopping the dynamics (see :mod:`granular.simulation`)."""

    trigger: Trigger
    needs_state: bool = True

    def observe(self, sim: "Simulation") -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Finish writing (called once, also after an error)."""
