"""Errors the command-line tools report as one line (``error: ...``) instead of a traceback.

Every console script of the package (``hil``, ``aeb-plant``, ``aeb-ecu``) reports the same kinds
of problem the same way: :data:`USER_ERRORS` become ``error: <first line>`` on stderr and exit
status 1; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import sys

import can

from aeb_hil.dbc.codec import DbcError


class HilError(Exception):
    """A problem the user can act on: bad input, a bus that cannot be opened, a node that died."""


#: exceptions reported as "error: ..." with exit status 1 (a traceback only with --debug)
USER_ERRORS: tuple[type[BaseException], ...] = (
    HilError,
    DbcError,
    can.CanError,
    OSError,
    ValueError,
)


def report_error(exc: BaseException, debug: bool) -> int:
    """Print ``error: ...`` (or re-raise with ``debug``) and return the exit status."""
    if debug:
        raise exc
    text = str(exc).strip() or type(exc).__name__
    print(f"error: {text.splitlines()[0]}", file=sys.stderr)  # noqa: T201 - the CLI's one line
    return 1
