"""Exceptions of the axis package."""


class AxisConfigError(ValueError):
    """A controller parameter is outside its allowed range."""
