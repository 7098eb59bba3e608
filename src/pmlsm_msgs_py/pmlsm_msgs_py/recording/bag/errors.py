"""What goes wrong writing or recovering a bag."""
from __future__ import annotations

from pmlsm_msgs_py.core.errors import PmlsmError


class BagError(PmlsmError, RuntimeError):
    """A bag cannot be written or recovered (bad path, unknown topic, closed writer...)."""


class TypeNameError(BagError, ValueError):
    """A message type name is not ``pkg/Type`` or ``pkg/msg/Type``."""


class DefinitionNotFoundError(BagError, FileNotFoundError):
    """No ``.msg`` file for a type (or one of its dependencies) in any share directory."""
