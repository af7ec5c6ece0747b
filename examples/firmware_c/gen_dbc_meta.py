"""Write ``dbc_meta.h``: the DBC facts that ``cantools generate_c_source`` does not emit.

cantools generates pack/unpack, frame IDs, lengths, cycle times and ``VAL_`` choices, but not
the ``E2EProtected`` attribute nor signal minimum/maximum as constants. This script reads them
from the same DBC, for the messages the given node sends or receives, and checks the layout
the firmware's E2E code relies on (``Checksum`` = byte 0, ``AliveCounter`` = low nibble of
byte 1, the layout ``aeb_hil/dbc/codec.py`` assumes as well).

Usage (run by the Makefile): ``python gen_dbc_meta.py DBC NODE OUT_HEADER``.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

import cantools
import cantools.database
from cantools.database.can.c_source import camel_to_snake_case

CHECKSUM_SIGNAL = "Checksum"
COUNTER_SIGNAL = "AliveCounter"
# (start bit, length) of the E2E fields, little endian (aeb_hil/dbc/codec.py: CRC in byte 0, 4-bit
# counter in the low nibble of byte 1)
E2E_LAYOUT = {CHECKSUM_SIGNAL: (0, 8), COUNTER_SIGNAL: (8, 4)}


def _is_protected(msg: cantools.database.Message) -> bool:
    attr = msg.dbc.attributes.get("E2EProtected") if msg.dbc is not None else None
    return attr is not None and attr.value in (1, "Yes")


def _check_layout(msg: cantools.database.Message) -> None:
    for name, (start, length) in E2E_LAYOUT.items():
        sig = next((s for s in msg.signals if s.name == name), None)
        if sig is None or sig.start != start or sig.length != length:
            raise SystemExit(
                f"error: {msg.name}: E2EProtected needs {name} at bit {start}, length {length}"
            )
        if sig.byte_order != "little_endian" or sig.is_signed:
            raise SystemExit(f"error: {msg.name}.{name} must be unsigned little endian")


def _c_double(value: float) -> str:
    text = repr(float(value))
    return f"({text})"


def generate(dbc_path: Path, node: str) -> str:
    db = cantools.database.load_file(str(dbc_path), database_format="dbc", strict=True)
    if not isinstance(db, cantools.database.Database):
        raise SystemExit(f"error: {dbc_path}: not a CAN database")
    prefix = f"{dbc_path.stem.upper()}_META"
    lines = [
        f"/* Generated from {dbc_path.name} by gen_dbc_meta.py for node {node}. Do not edit. */",
        f"#ifndef {prefix}_H",
        f"#define {prefix}_H",
        "",
    ]
    for msg in db.messages:
        sends = node in msg.senders
        receives = any(node in sig.receivers for sig in msg.signals)
        if not (sends or receives):
            continue
        snake = camel_to_snake_case(msg.name).upper()
        protected = _is_protected(msg)
        if protected:
            _check_layout(msg)
        lines.append(f"#define {prefix}_{snake}_E2E_PROTECTED ({int(protected)})")
        if sends:
            for sig in msg.signals:
                if sig.minimum is None or sig.maximum is None:
                    continue
                sig_snake = camel_to_snake_case(sig.name).upper()
                lines.append(f"#define {prefix}_{snake}_{sig_snake}_MIN {_c_double(sig.minimum)}")
                lines.append(f"#define {prefix}_{snake}_{sig_snake}_MAX {_c_double(sig.maximum)}")
    lines += ["", f"#endif /* {prefix}_H */", ""]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 3:
        sys.stderr.write("usage: gen_dbc_meta.py DBC NODE OUT_HEADER\n")
        return 2
    dbc_path, node, out = Path(args[0]), args[1], Path(args[2])
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(generate(dbc_path, node), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
