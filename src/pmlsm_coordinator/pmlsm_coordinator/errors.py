"""Exceptions of the coordinator package."""


class CoordinatorConfigError(ValueError):
    """A reference, strategy or gain parameter is outside its allowed range."""
