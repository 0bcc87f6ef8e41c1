"""Errors raised by the readers in :mod:`cg.io`."""
from __future__ import annotations


class DumpError(ValueError):
    """A dump (or wall log) file cannot be read into a :class:`cg.Frame`.

    The message always starts with the offending file path (or glob pattern)
    followed by ``': '`` and says what is wrong and, where it helps, the line.
    """
