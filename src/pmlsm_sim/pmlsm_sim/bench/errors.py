"""Errors of the bench's commands."""

from pmlsm_msgs_py.core.errors import PmlsmError


class InputError(PmlsmError, ValueError):
    """A file, field or command-line argument is refused; the message names it and what is
    allowed. The ``pmlsm`` command prints it on one line and exits 2."""


class LaunchError(PmlsmError, RuntimeError):
    """The graph could not be run to the end; the message names the node."""


class ScenarioError(InputError):
    """A scenario file or option is malformed; the message names the field."""
