"""``hil``: the aeb-hil command line; each subcommand module defines ``register()``."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from aeb_hil.bus.errors import USER_ERRORS, ArgumentParser, report_error
from aeb_hil.hil_runner import bus_cmd, busload, commands, trace, vm_cmd

# each defines register(subparsers), adding one or more subcommands
SUBCOMMANDS = (
    bus_cmd,  # hil bus
    busload,  # hil busload
    trace,  # hil trace record|decode|stats
    commands,  # hil run|sweep|report
    vm_cmd,  # hil vm: a command next to a real vcan0 in a QEMU guest
)


def build_parser() -> argparse.ArgumentParser:
    parser = ArgumentParser(
        prog="hil",
        description="aeb-hil: CAN-bus hardware-in-the-loop bench for intersection AEB ECUs",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS:
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:
        return _reader_gone()
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except USER_ERRORS as exc:
        return report_error(exc, args.debug)


def _reader_gone() -> int:
    """The reader of our output went away (``hil trace decode run.log | head``): stop quietly,
    as the can-utils do, and keep Python's final flush of stdout from raising again."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
