"""``hil``: the aeb-hil command line; each subcommand module defines ``register()``."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

import can

from aeb_hil.dbc.codec import DbcError
from aeb_hil.hil_runner.errors import HilError

# module name -> it defines register(subparsers) adding one or more subcommands
SUBCOMMAND_MODULES = (
    "aeb_hil.hil_runner.transport",  # hil bus
    "aeb_hil.hil_runner.busload",  # hil busload
    "aeb_hil.hil_runner.trace",  # hil trace record|decode|stats
    "aeb_hil.hil_runner.commands",  # hil run|sweep|report
    "aeb_hil.hil_runner.vm",  # hil vm: a command next to a real vcan0 in a QEMU guest
)

#: exceptions reported as "error: ..." with exit status 1 (a traceback only with --debug)
USER_ERRORS: tuple[type[BaseException], ...] = (
    HilError,
    DbcError,
    can.CanError,
    OSError,
    ValueError,
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hil",
        description="aeb-hil: CAN-bus hardware-in-the-loop bench for intersection AEB ECUs",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:  # a real import problem inside the module
                raise
            continue
        module.register(sub)
    return parser


def report_error(exc: BaseException, debug: bool) -> int:
    """Print ``error: ...`` (or re-raise with --debug) and return the exit status."""
    if debug:
        raise exc
    text = str(exc).strip() or type(exc).__name__
    print(f"error: {text.splitlines()[0]}", file=sys.stderr)
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS as exc:
        return report_error(exc, args.debug)


if __name__ == "__main__":
    raise SystemExit(main())
