"""Exceptions of the identification package."""


class IdentificationConfigError(ValueError):
    """An identifier parameter is outside its allowed range."""
