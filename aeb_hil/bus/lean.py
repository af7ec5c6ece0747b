"""``python -m aeb_hil.bus.lean MODULE [ARG ...]``: run a node's module as ``python -m MODULE``
would, without python-can's MF4 backend.

``import can`` imports ``can.io.mf4``, which imports asammdf when it is installed (it is, for
``--trace x.mf4``), and with it pandas and numpy: 0.42 s of the 0.48 s that ``import can``
takes on this project's machine, in every process that opens a bus. The broker and the ECU
never read or write MF4, nor does the plant unless its trace is an ``.mf4``; the runner starts
them through this module, which makes ``import asammdf`` fail in that process only (python-can
then treats MF4 as not installed: an ``.mf4`` path is the usual one-line error). Everything
else runs unchanged: the module is run with :func:`runpy.run_module` as ``__main__``, with
``sys.argv`` as ``python -m MODULE ARG ...`` would give it.
"""

from __future__ import annotations

import runpy
import sys


def command(module: str) -> list[str]:
    """The argv that starts ``module`` the lean way: ``python -m aeb_hil.bus.lean MODULE``."""
    return [sys.executable, "-m", "aeb_hil.bus.lean", module]


def skip_mf4() -> bool:
    """Make ``import asammdf`` fail in this process; False (nothing done) when python-can or
    asammdf is already imported, since then it is too late to matter."""
    if "can" in sys.modules or "asammdf" in sys.modules:
        return False
    sys.modules["asammdf"] = None  # type: ignore[assignment]  # the import system's "not found"
    return True


def main(argv: list[str]) -> None:
    if not argv or argv[0].startswith("-"):
        sys.exit("usage: python -m aeb_hil.bus.lean MODULE [ARG ...]")
    skip_mf4()
    module = argv[0]
    sys.argv = [module, *argv[1:]]
    runpy.run_module(module, run_name="__main__", alter_sys=True)


if __name__ == "__main__":
    main(sys.argv[1:])
