"""Issue 15.3: a reader that goes away is not an error (`hil trace decode run.log | head`)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

SAMPLE = Path(__file__).resolve().parents[1] / "fixtures" / "sample.log"


def test_decode_into_a_closed_pipe_exits_0_silently(tmp_path: Path) -> None:
    big = tmp_path / "big.log"
    big.write_text(SAMPLE.read_text() * 2000)  # far more than a pipe buffer of output
    proc = subprocess.Popen(
        [sys.executable, "-m", "aeb_hil.hil_runner.cli", "trace", "decode", str(big)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    assert proc.stdout is not None and proc.stderr is not None
    first = proc.stdout.readline()
    proc.stdout.close()  # as `head -1` does
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 0, err
    assert first and err == ""
