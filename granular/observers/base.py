"""The observer interface (see the package docstring)."""

from __future__ import annotations

import typing

from ..triggers import Trigger

if typing.TYPE_CHECKING:
    from ..simulation import Simulation


class Observer:
    """Acts when ``trigger`` fires. ``observe`` sees every particle at ``sim.engine.time``."""

    trigger: Trigger

    def observe(self, sim: "Simulation") -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Finish writing (called once, also after an error)."""
