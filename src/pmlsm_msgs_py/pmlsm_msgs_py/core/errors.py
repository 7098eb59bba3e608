"""The one base of every error class the project defines.

Each package's errors keep the built-in class a caller already catches (a bad parameter is
still a ``ValueError``, a failed lifecycle transition a ``RuntimeError``) and derive from
:class:`PmlsmError` as well, so that a program embedding the bench can catch the project's
own errors, and only those, with one ``except PmlsmError`` (a check that raises a plain
built-in error is not caught by it; README, "Layout"). Pure standard library: every
package, the pure maths modules included, imports it.
"""
from __future__ import annotations

__all__ = ['PmlsmError']


class PmlsmError(Exception):
    """An error raised by this project (a refused input, a run that cannot go on, ...)."""
