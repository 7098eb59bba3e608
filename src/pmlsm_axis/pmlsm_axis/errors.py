"""Exceptions of the axis package."""

from pmlsm_msgs_py.core.errors import PmlsmError


class AxisConfigError(PmlsmError, ValueError):
    """A controller parameter is outside its allowed range."""
