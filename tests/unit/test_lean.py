"""Issue 14, start-up: ``python -m aeb_hil.bus.lean MODULE`` runs a node without python-can's
MF4 backend (asammdf and pandas: 0.42 s of every process that imported python-can)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

PROBE = """
import sys
import can
import can.io.mf4
print("argv", sys.argv[1:])
print("asammdf", can.io.mf4.asammdf is not None, "pandas" in sys.modules)
"""


def _run(args: list[str], cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=60,
        env={"PYTHONPATH": str(cwd), "PATH": ""},
    )


@pytest.fixture
def probe(tmp_path: Path) -> Path:
    (tmp_path / "lean_probe.py").write_text(PROBE)
    return tmp_path


def test_a_lean_module_runs_as_main_with_its_arguments_and_no_mf4_backend(probe: Path) -> None:
    pytest.importorskip("asammdf")  # without it there is nothing to leave out
    lean = _run(["-m", "aeb_hil.bus.lean", "lean_probe", "--mode", "lockstep"], probe)
    assert lean.returncode == 0, lean.stderr
    assert "argv ['--mode', 'lockstep']" in lean.stdout
    assert "asammdf False False" in lean.stdout
    # the control: the same module run plainly has python-can's MF4 backend
    plain = _run(["-m", "lean_probe", "--mode", "lockstep"], probe)
    assert plain.returncode == 0, plain.stderr
    assert "asammdf True True" in plain.stdout


def test_a_lean_node_refuses_an_mf4_trace_in_one_line(tmp_path: Path) -> None:
    """What a lean process cannot do it says, as a missing asammdf is said."""
    code = (
        "import sys\n"
        "from aeb_hil.bus.lean import skip_mf4\n"
        "assert skip_mf4()\n"
        "from aeb_hil.bus.errors import HilError\n"
        "from aeb_hil.bus.mf4 import Mf4Writer\n"
        "try:\n"
        f"    Mf4Writer({str(tmp_path / 'x.mf4')!r})\n"
        "except HilError as exc:\n"
        "    print(exc)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    assert out.stdout.strip() == (
        ".mf4 needs asammdf: pip install 'aeb-hil[mf4]' (or pip install asammdf)"
    )


def test_without_a_module_it_says_how_to_call_it() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "aeb_hil.bus.lean"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 1
    assert "usage: python -m aeb_hil.bus.lean MODULE" in out.stderr
