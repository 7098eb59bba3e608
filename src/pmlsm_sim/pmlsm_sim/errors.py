"""Exceptions of the simulator package."""

from pmlsm_msgs_py.core.errors import PmlsmError


class SimConfigError(PmlsmError, ValueError):
    """A motor, drive or load parameter is outside its allowed range."""
