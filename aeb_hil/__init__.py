"""aeb-hil: a CAN-bus hardware-in-the-loop bench for 5G-connected intersection AEB ECUs.

One import namespace, layered bottom to top (docs/architecture.md):

- :mod:`aeb_hil.dbc`: the contract: DBC files, codec, E2E, SecOC, the VAL_ enumerations;
- :mod:`aeb_hil.bus`: clock, scheduler, receiver, opening a bus, the default transport;
- :mod:`aeb_hil.plant` and :mod:`aeb_hil.ecu_emulator`: the two nodes, side by side;
- :mod:`aeb_hil.hil_runner`: scenarios, runs, sweeps, verdicts, traces, reports, the CLI;
- :mod:`aeb_hil.vm`: a command next to a real SocketCAN vcan0 in a QEMU guest.
"""

from __future__ import annotations

from importlib import metadata

try:
    __version__ = metadata.version("aeb-hil")
except metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"
