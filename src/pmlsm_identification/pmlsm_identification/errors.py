"""Exceptions of the identification package."""

from pmlsm_msgs_py.core.errors import PmlsmError


class IdentificationConfigError(PmlsmError, ValueError):
    """An identifier parameter is outside its allowed range."""
