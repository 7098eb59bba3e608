"""Exceptions of the identification package."""

from pmlsm_msgs_py.core.errors import PmlsmError


class IdentificationConfigError(PmlsmError, ValueError):
    """An identifier parameter is outside its allowed range."""


class IdentificationInputError(PmlsmError, ValueError):
    """A sample or parameter vector given to the estimator is not finite or has the wrong shape."""
