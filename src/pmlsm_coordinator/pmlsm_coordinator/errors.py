"""Exceptions of the coordinator package."""

from pmlsm_msgs_py.core.errors import PmlsmError


class CoordinatorConfigError(PmlsmError, ValueError):
    """A reference, strategy or gain parameter is outside its allowed range."""


class CoordinatorInputError(PmlsmError, ValueError):
    """A sample or estimate given to the coordinator is not finite or has the wrong shape."""
