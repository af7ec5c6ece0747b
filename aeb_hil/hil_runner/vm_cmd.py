"""``hil vm``: the command line of :mod:`aeb_hil.vm`."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path
from types import FrameType

from aeb_hil.bus.errors import HilError
from aeb_hil.vm.config import (
    DEFAULT_CPUS,
    DEFAULT_MEMORY_MIB,
    DEFAULT_TIMEOUT_S,
    VmConfig,
)
from aeb_hil.vm.guest import (
    run_vm,
)


# --- command line ----------------------------------------------------------------------------
class _Signalled(Exception):
    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


@contextlib.contextmanager
def _signals_raise(signums: Sequence[int]) -> Iterator[None]:
    """SIGTERM/SIGHUP raise :class:`_Signalled`, SIGINT KeyboardInterrupt (``finally`` stops QEMU).

    SIGINT gets a handler too: a process started in the background by a non-interactive shell
    inherits SIGINT ignored, and an ignored Ctrl-C must not leave the guest running unnoticed.
    """

    def handler(signum: int, frame: FrameType | None) -> None:
        if signum == signal.SIGINT:
            raise KeyboardInterrupt  # as usual, even where SIGINT was ignored at start-up
        raise _Signalled(signum)

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, handler) for s in signums}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


def _parse_env(items: Sequence[str]) -> tuple[tuple[str, str], ...]:
    pairs = []
    for item in items:
        name, eq, value = item.partition("=")
        if not eq:
            if name not in os.environ:
                raise HilError(f"--env {name}: not set on the host")
            value = os.environ[name]
        pairs.append((name, value))
    return tuple(pairs)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "vm",
        help="run a command next to a real SocketCAN vcan0 in a QEMU guest",
        description=(
            "Boot a stock kernel under QEMU with the host's / shared read-only, bring up vcan0 "
            "and run COMMAND there in the current directory; its output streams here and its "
            "exit code is ours. For kernels without SocketCAN (many CI runners). Needs "
            "tools/vm-deps.sh. In the guest: AEB_HIL_IN_VM=1, AEB_HIL_VM_OUT=a writable results "
            "directory, TMPDIR and HOME on tmpfs."
        ),
        epilog="example: hil vm --out results -- pytest -m vcan --junitxml=results/junit.xml",
    )
    p.add_argument(
        "--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
        help="kill the guest after S seconds, boot included (default %(default)g)",
    )  # fmt: skip
    p.add_argument(
        "--memory", type=int, default=DEFAULT_MEMORY_MIB, metavar="MB",
        help="guest memory in MiB (default %(default)s)",
    )  # fmt: skip
    p.add_argument(
        "--cpus", type=int, default=DEFAULT_CPUS, metavar="N",
        help="guest vCPUs (default %(default)s)",
    )  # fmt: skip
    p.add_argument(
        "--keep-going", action="store_true",
        help="run COMMAND even if vcan0 could not be set up (default: fail before it)",
    )  # fmt: skip
    p.add_argument(
        "--out", type=Path, metavar="DIR",
        help="host directory shared read-write at the same path, exported as AEB_HIL_VM_OUT "
        "(default: a temporary directory, discarded)",
    )  # fmt: skip
    p.add_argument(
        "-e", "--env", action="append", default=[], metavar="NAME[=VALUE]",
        help="also set NAME in the guest (from the host when no VALUE); repeatable",
    )  # fmt: skip
    p.add_argument("--kernel", type=Path, help="kernel image vmlinuz-VERSION (default: newest)")
    p.add_argument(
        "--accel", choices=("tcg", "kvm"), default=os.environ.get("AEB_HIL_VM_ACCEL", "tcg"),
        help="tcg: software emulation, works everywhere (default); kvm: when /dev/kvm works",
    )  # fmt: skip
    p.add_argument(
        "--verbose", action="store_true", help="kernel messages, boot time and the console log"
    )
    p.add_argument(
        "command",
        nargs=argparse.REMAINDER,
        metavar="-- COMMAND [ARGS...]",
        help="what to run in the guest, next to its vcan0",
    )
    p.set_defaults(func=cmd_vm)


def cmd_vm(args: argparse.Namespace) -> int:
    argv = list(args.command)
    if argv and argv[0] == "--":
        argv = argv[1:]
    if not argv:
        raise HilError("vm: no command given (hil vm [OPTIONS] -- COMMAND [ARGS...])")
    config = VmConfig(
        timeout_s=args.timeout,
        memory_mib=args.memory,
        cpus=args.cpus,
        keep_going=args.keep_going,
        out_dir=args.out,
        extra_env=_parse_env(args.env),
        kernel=args.kernel,
        accel=args.accel,
        verbose=args.verbose,
    )
    try:
        with _signals_raise((signal.SIGINT, signal.SIGTERM, signal.SIGHUP)):
            result = run_vm(argv, config)
    except _Signalled as exc:
        print(f"error: vm: stopped by {exc} (the guest was killed)", file=sys.stderr)
        return 128 + exc.signum
    if args.verbose:
        print(
            f"vm: boot {result.boot_s:.1f} s, total {result.total_s:.1f} s, "
            f"exit code {result.exit_code}",
            file=sys.stderr,
        )
    return result.exit_code
