"""Exceptions of the axis package."""

from pmlsm_msgs_py.core.errors import PmlsmError


class AxisConfigError(PmlsmError, ValueError):
    """A controller parameter is outside its allowed range."""


class AxisInputError(PmlsmError, ValueError):
    """A sample given to the position loop is not finite or has the wrong shape."""
