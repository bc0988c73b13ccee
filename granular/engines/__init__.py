"""Engines advance a :class:`granular.state.State` in time; both share one interface (base.Engine)."""

from .base import Engine, CollapseError, make_engine

__all__ = ["Engine", "CollapseError", "make_engine"]
