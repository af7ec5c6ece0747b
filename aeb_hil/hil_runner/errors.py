"""Errors that the command-line tools report as one line (``error: ...``) instead of a traceback."""

from __future__ import annotations


class HilError(Exception):
    """A problem the user can act on: bad input, a bus that cannot be opened, a node that died."""
