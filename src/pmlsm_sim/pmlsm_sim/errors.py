"""Exceptions of the simulator package."""


class SimConfigError(ValueError):
    """A motor, drive or load parameter is outside its allowed range."""
