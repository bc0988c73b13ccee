"""The version of granular (one place; the package, the outputs and the wheel read it)."""

__version__ = "0.1.0"
