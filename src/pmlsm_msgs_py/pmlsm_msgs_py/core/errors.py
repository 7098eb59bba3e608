"""The one base of every error class the project defines.

Each package's errors keep the built-in class a caller already catches (a bad parameter is
still a ``ValueError``, a failed lifecycle transition a ``RuntimeError``) and derive from
:class:`PmlsmError` as well, so that a program embedding the bench can catch the project's
own errors, and only those, with one ``except PmlsmError``. A plain built-in error is raised
only for a broken invariant of the code itself, with a ``# builtin:`` reason beside it
(``tools/structure_lint.py``). Pure standard library: every package, the pure maths modules
included, imports it.
"""
from __future__ import annotations

__all__ = ['OperationError', 'PmlsmError', 'SettingError']


class PmlsmError(Exception):
    """An error raised by this project (a refused input, a run that cannot go on, ...)."""


class SettingError(PmlsmError, ValueError):
    """A setting given to the project's runtime is refused (an argument, an environment
    variable, a run id); the message names it and what is allowed."""


class OperationError(PmlsmError, RuntimeError):
    """The runtime could not do what it was asked (no free domain, a process that did not
    answer, a writer's identity rmw would not give); the message says what and why."""
