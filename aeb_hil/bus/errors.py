"""Errors the command-line tools report as one line (``error: ...``) instead of a traceback.

Every console script of the package (``hil``, ``aeb-plant``, ``aeb-ecu``) reports the same kinds
of problem the same way: :data:`USER_ERRORS` become ``error: <first line>`` on stderr and exit
status 1; ``--debug`` shows the traceback instead.
"""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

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


class HelpFormatter(argparse.HelpFormatter):
    """Help that shows each option's default (unless it is None/False or already in the text)."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if text == argparse.SUPPRESS:
            return text
        if (
            "%(default)" in text
            or "(default" in text
            or not action.option_strings
            or action.default is None
            or action.default is False
            or action.default == argparse.SUPPRESS
        ):
            return text
        return f"{text} (default: %(default)s)" if text else "default: %(default)s"


class ArgumentParser(argparse.ArgumentParser):
    """argparse with the package's conventions: a usage error is one ``error:`` line that names
    the command and points to ``--help`` (not the usage block, which lists every python-can
    interface), exit status 2; help shows defaults. Subcommand parsers inherit the class."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (see '{self.prog} --help')\n")
