"""``hil vm``: a command next to a real SocketCAN vcan0 in a QEMU guest, on a kernel without CAN.

Tests marked ``vm`` boot a guest (about 5 s each under software emulation) and are skipped, with
the reason, when QEMU, a kernel with modules or a static busybox is missing (tools/vm-deps.sh
installs them). The others check the host-side pieces without booting anything.

Every boot is judged by what the guest leaves behind: the exit code, files in the results
directory (``AEB_HIL_VM_OUT``), the exact output. "No QEMU left" is checked by the process name
that ``hil vm`` gives QEMU (``aeb-hil-vm-<pid of hil>-<n>``), after first seeing that name live,
so the check cannot pass just because the pattern is wrong.
"""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from aeb_hil import vm
from aeb_hil.bus.errors import HilError

REPO = Path(__file__).resolve().parents[2]
HIL = [sys.executable, "-m", "aeb_hil.hil_runner.cli"]
FRAMES = 100
QEMU_SEEN_TIMEOUT_S = 30.0  # time to see QEMU start (Python start-up plus initramfs build)
RUN_TIMEOUT_S = 120.0  # generous bound for one small guest run under TCG


def _vm_missing() -> str | None:
    if os.environ.get("AEB_HIL_IN_VM") == "1":
        return "already inside a hil vm guest (no nested emulation)"
    try:
        vm.find_qemu()
        vm.find_kernel()
        vm.find_busybox()
    except HilError as exc:
        return str(exc)
    return None


MISSING = _vm_missing()
needs_vm = pytest.mark.skipif(MISSING is not None, reason=f"hil vm cannot run here: {MISSING}")


def _hil_vm(
    *args: str, cwd: Path | None = None, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*HIL, "vm", *args],
        cwd=cwd or REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S + 60,
        check=False,
    )


def _qemu_pids(hil_pid: int) -> list[int]:
    done = subprocess.run(
        ["pgrep", "-f", f"aeb-hil-vm-{hil_pid}-"], capture_output=True, text=True, check=False
    )
    return [int(pid) for pid in done.stdout.split()]


def _wait_for_qemu(proc: subprocess.Popen[str]) -> list[int]:
    deadline = time.monotonic() + QEMU_SEEN_TIMEOUT_S
    while time.monotonic() < deadline and proc.poll() is None:
        if pids := _qemu_pids(proc.pid):
            return pids
        time.sleep(0.05)
    raise AssertionError(f"never saw QEMU of hil pid {proc.pid} (hil exit {proc.poll()})")


# --- booting a guest -------------------------------------------------------------------------
@pytest.mark.vm
@needs_vm
def test_exit_code_output_and_environment(tmp_path: Path) -> None:
    script = (
        'echo "in-vm=$AEB_HIL_IN_VM cwd=$PWD home=$HOME tmp=$TMPDIR"'
        ' "bytecode=$PYTHONDONTWRITEBYTECODE"; '
        'echo "vcan0=$(cat /sys/class/net/vcan0/operstate)"; '
        "echo to-stderr >&2; "
        'echo written > "$AEB_HIL_VM_OUT/note.txt"; '
        "exit 7"
    )
    out = tmp_path / "out"
    done = _hil_vm("--out", str(out), "--", "sh", "-c", script, cwd=tmp_path)
    assert done.returncode == 7, done.stderr
    assert done.stdout == (
        f"in-vm=1 cwd={tmp_path} home=/root tmp=/tmp bytecode=1\n"
        "vcan0=unknown\n"  # a vcan interface that is up reports "unknown" (no carrier concept)
        "to-stderr\n"
    )
    assert (out / "note.txt").read_text() == "written\n"
    assert "Traceback" not in done.stderr


@pytest.mark.vm
@needs_vm
def test_candump_receives_what_cansend_sent(tmp_path: Path) -> None:
    # cansend only once candump's raw socket is bound to vcan0 (listed in the kernel's receive
    # list), so the frame cannot be missed; the loop is bounded.
    script = textwrap.dedent(
        """
        candump -L -n 1 vcan0 > "$AEB_HIL_VM_OUT/dump.log" & pid=$!
        bound() {
            while read -r dev rest; do [ "$dev" = vcan0 ] && return 0; done \\
                < /proc/net/can/rcvlist_all
            return 1
        }
        n=0
        until bound; do n=$((n + 1)); [ $n -gt 100000 ] && exit 90; done
        cansend vcan0 123#DEADBEEF
        wait $pid
        """
    )
    done = _hil_vm("--out", str(tmp_path), "--", "sh", "-c", script)
    assert done.returncode == 0, done.stdout + done.stderr
    fields = (tmp_path / "dump.log").read_text().split()
    assert fields[1:] == ["vcan0", "123#DEADBEEF"], fields


PEER = textwrap.dedent(
    """
    import json, os, sys, time
    from pathlib import Path
    import can

    name, other = sys.argv[1], sys.argv[2]
    own_id, other_id = int(sys.argv[3], 16), int(sys.argv[4], 16)
    own_echo, frames = sys.argv[5] == "1", int(sys.argv[6])
    out, tmp = Path(os.environ["AEB_HIL_VM_OUT"]), Path(os.environ["TMPDIR"])
    DATA, END, FIN = 0, 1, 2
    got = {"own": [], "other": [], "foreign": 0, "ends": []}

    def note(msg):
        if msg.arbitration_id not in (own_id, other_id):
            got["foreign"] += 1
            return
        who = "own" if msg.arbitration_id == own_id else "other"
        if msg.data[0] == DATA:
            got[who].append(msg.data[1])
        else:
            got["ends"].append(f"{who}:{msg.data[0]}")

    def send(*data):
        bus.send(can.Message(arbitration_id=own_id, data=list(data), is_extended_id=False))

    with can.Bus(interface="socketcan", channel="vcan0", receive_own_messages=own_echo) as bus:
        # lockstep start: both sockets are bound before anyone sends
        (tmp / f"{name}.ready").touch()
        deadline = time.monotonic() + 60
        while not (tmp / f"{other}.ready").exists():
            if time.monotonic() > deadline:
                sys.exit(f"{name}: {other} never got ready")
            time.sleep(0.005)
        for i in range(frames):
            send(DATA, i)
        send(END)
        # END then FIN: once the other's FIN is here, the other has seen all of ours and
        # anything the kernel would loop back to us has been queued long before
        while "other:2" not in got["ends"]:
            if time.monotonic() > deadline:
                sys.exit(f"{name}: no FIN from {other}: {got['ends']}")
            msg = bus.recv(timeout=1.0)
            if msg is not None:
                note(msg)
                if msg.arbitration_id == other_id and msg.data[0] == END:
                    send(FIN)
        while (msg := bus.recv(timeout=0)) is not None:
            note(msg)
    got["executable"] = sys.executable
    got["interface"] = bus.channel_info
    (out / f"{name}.json").write_text(json.dumps(got))
    """
)


@pytest.mark.vm
@needs_vm
def test_host_venv_python_exchanges_frames_on_socketcan(tmp_path: Path) -> None:
    """Two processes of the host's venv Python on can.Bus(socketcan, vcan0), through the API."""
    (tmp_path / "peer.py").write_text(PEER)
    n = str(FRAMES)
    script = (
        f'"$0" peer.py A B 100 200 0 {n} & a=$!; '  # A: no own echo (the default)
        f'"$0" peer.py B A 200 100 1 {n} & b=$!; '  # B: receive_own_messages=True
        "wait $a; ra=$?; wait $b; rb=$?; exit $((ra | rb))"
    )
    output = io.BytesIO()
    code = vm.run_in_vm(
        ["sh", "-c", script, sys.executable],
        timeout_s=RUN_TIMEOUT_S,
        out_dir=tmp_path,
        cwd=tmp_path,
        stdout=output,
    )
    assert code == 0, output.getvalue().decode(errors="replace")
    a = json.loads((tmp_path / "A.json").read_text())
    b = json.loads((tmp_path / "B.json").read_text())
    everything = list(range(FRAMES))
    assert sorted(a["other"]) == everything  # all of B's, each once
    assert sorted(b["other"]) == everything  # all of A's, each once
    assert a["own"] == [] and "own:1" not in a["ends"]  # no echo without receive_own_messages
    assert sorted(b["own"]) == everything and "own:1" in b["ends"]  # echo when asked for
    assert a["foreign"] == b["foreign"] == 0
    assert a["executable"] == b["executable"] == sys.executable
    assert "vcan0" in a["interface"]


@pytest.mark.vm
@needs_vm
def test_timeout_kills_the_guest() -> None:
    proc = subprocess.Popen(
        [*HIL, "vm", "--timeout", "20", "--", "sleep", "600"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert _wait_for_qemu(proc)
        _, stderr = proc.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == 1
    assert stderr.strip().splitlines()[-1].startswith("error: ")
    assert "timed out after 20 s" in stderr
    assert "Traceback" not in stderr
    assert _qemu_pids(proc.pid) == []


@pytest.mark.vm
@needs_vm
@pytest.mark.parametrize(
    ("signum", "status", "message"),
    [
        (signal.SIGTERM, 128 + signal.SIGTERM, "stopped by SIGTERM"),
        (signal.SIGINT, 130, "error: interrupted"),
        (signal.SIGKILL, -signal.SIGKILL, None),  # hil dies outright: QEMU dies with it
    ],
)
def test_signal_to_hil_leaves_no_qemu(signum: int, status: int, message: str | None) -> None:
    proc = subprocess.Popen(
        [*HIL, "vm", "--", "sleep", "600"],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        qemu = _wait_for_qemu(proc)
        proc.send_signal(signum)
        _, stderr = proc.communicate(timeout=30)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == status, stderr
    if message is not None:
        assert message in stderr and "Traceback" not in stderr
    deadline = time.monotonic() + 10  # the kernel delivers PDEATHSIG; QEMU needs a moment
    while _qemu_pids(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _qemu_pids(proc.pid) == []
    for pid in qemu:
        assert not Path(f"/proc/{pid}").exists() or "zombie" in _state(pid)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return "zombie"


# --- without booting -------------------------------------------------------------------------
def test_missing_qemu_is_one_line_naming_the_deps_script() -> None:
    env = {**os.environ, "AEB_HIL_QEMU": "/nonexistent/qemu-system-x86_64"}
    done = _hil_vm("--", "true", env=env)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        "error: qemu-system-x86_64 not found: install it with tools/vm-deps.sh"
    ]


def test_missing_kernel_is_one_line(tmp_path: Path) -> None:
    env = {**os.environ, "AEB_HIL_QEMU": sys.executable}  # any binary: the kernel check is next
    missing = tmp_path / "vmlinuz-0.0"
    done = _hil_vm("--kernel", str(missing), "--", "true", env=env)
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [f"error: kernel {missing}: no such file"]
    missing.write_bytes(b"not a kernel")  # present, but no /lib/modules/0.0 beside it
    done = _hil_vm("--kernel", str(missing), "--", "true", env=env)
    [line] = done.stderr.strip().splitlines()
    assert line.startswith("error: kernel ") and "/lib/modules/VERSION/modules.dep" in line


def test_no_kernel_in_boot_dir_names_the_deps_script(tmp_path: Path) -> None:
    with pytest.raises(HilError, match=r"tools/vm-deps\.sh"):
        vm.find_kernel(boot_dir=tmp_path)


def test_no_command_is_an_error() -> None:
    done = _hil_vm("--timeout", "5")
    assert done.returncode == 1
    assert done.stderr.startswith("error: vm: no command given")


@pytest.mark.parametrize(
    ("path", "name"),
    [
        ("kernel/net/can/can-raw.ko", "can_raw"),
        ("kernel/net/can/can-raw.ko.xz", "can_raw"),
        ("kernel/fs/9p/9p.ko.zst", "9p"),
        ("kernel/net/9p/9pnet_virtio.ko.gz", "9pnet_virtio"),
        ("vcan.ko", "vcan"),
    ],
)
def test_module_name(path: str, name: str) -> None:
    assert vm.module_name(path) == name


def test_resolve_modules_puts_dependencies_first_and_skips_builtins() -> None:
    deps = vm.parse_modules_dep(
        "kernel/a/vcan.ko: kernel/a/can-dev.ko\n"
        "kernel/a/can-dev.ko:\n"
        "kernel/b/9p.ko: kernel/b/9pnet.ko kernel/b/netfs.ko\n"
        "kernel/b/9pnet.ko:\n"
        "kernel/b/netfs.ko:\n"
        "kernel/c/virtio_pci.ko: kernel/c/virtio.ko\n"
        "kernel/c/virtio.ko:\n"
    )
    order = vm.resolve_modules(["9p", "vcan", "can-dev"], deps, frozenset({"virtio_pci"}))
    assert order == [
        "kernel/b/9pnet.ko",
        "kernel/b/netfs.ko",
        "kernel/b/9p.ko",
        "kernel/a/can-dev.ko",
        "kernel/a/vcan.ko",
    ]
    assert vm.resolve_modules(["virtio_pci"], deps, frozenset({"virtio_pci"})) == []
    with pytest.raises(HilError, match="no_such"):
        vm.resolve_modules(["no_such"], deps, frozenset())


def test_cpio_newc_layout() -> None:
    cpio = vm.CpioWriter()
    cpio.directory("bin")
    cpio.file("bin/x", b"hello", mode=0o755)
    cpio.symlink("bin/y", "x")
    cpio.char_device("dev/console", 5, 1)
    data = cpio.getvalue()
    entries = []
    offset = 0
    while True:
        header = data[offset : offset + 110]
        assert header[:6] == b"070701"
        fields = [int(header[6 + 8 * i : 14 + 8 * i], 16) for i in range(13)]
        mode, size, rmaj, rmin, namesize = fields[1], fields[6], fields[9], fields[10], fields[11]
        name = data[offset + 110 : offset + 110 + namesize - 1].decode()
        offset += 110 + namesize
        offset += -offset % 4
        body = data[offset : offset + size]
        offset += size + (-size % 4)
        if name == "TRAILER!!!":
            break
        entries.append((name, oct(mode), body, (rmaj, rmin)))
    assert offset == len(data)
    assert entries == [
        ("bin", "0o40755", b"", (0, 0)),
        ("bin/x", "0o100755", b"hello", (0, 0)),
        ("bin/y", "0o120777", b"x", (0, 0)),
        ("dev/console", "0o20600", b"", (5, 1)),
    ]


def test_guest_environment() -> None:
    host = {
        "PATH": "/usr/bin:/bin",
        "PYTEST_ADDOPTS": "-x",
        "CAN_INTERFACE": "remote",  # the host's bus choice must not follow into the guest
        "SECRET_TOKEN": "x",
        "CI": "true",
    }
    env = vm.guest_environment("/out", host_env=host, extra=[("EXTRA", "1"), ("HOME", "/h")])
    assert set(vm.STANDARD_PATH) <= set(env["PATH"].split(":"))
    assert env["PYTEST_ADDOPTS"] == "-x -p no:cacheprovider"
    assert "CAN_INTERFACE" not in env and "SECRET_TOKEN" not in env
    assert env["CI"] == "true" and env["EXTRA"] == "1" and env["HOME"] == "/h"
    assert env["AEB_HIL_IN_VM"] == "1" and env["AEB_HIL_VM_OUT"] == "/out"
    assert env["TMPDIR"] == "/tmp" and env["PYTHONDONTWRITEBYTECODE"] == "1"
    if sys.prefix != sys.base_prefix:  # run from a venv: its bin comes first
        assert env["PATH"].split(":")[0] == str(Path(sys.executable).parent)


def test_resolve_command_makes_argv0_absolute() -> None:
    path = os.environ["PATH"]
    assert vm.resolve_command(["sh", "-c", "x"], path)[0].endswith("/sh")
    assert vm.resolve_command(["./run.sh", "a"], path) == ["./run.sh", "a"]
    with pytest.raises(HilError, match="command not found"):
        vm.resolve_command(["no-such-command-aeb"], path)


@pytest.mark.parametrize(
    ("field", "kwargs"),
    [
        ("timeout_s", {"timeout_s": 0}),
        ("memory_mib", {"memory_mib": vm.MIN_MEMORY_MIB - 1}),
        ("cpus", {"cpus": 0}),
        ("accel", {"accel": "hvf"}),
        ("extra_env", {"extra_env": (("1BAD", "x"),)}),
    ],
)
def test_config_validation_names_the_field(field: str, kwargs: dict[str, object]) -> None:
    with pytest.raises(ValueError, match=field):
        vm.VmConfig(**kwargs)  # type: ignore[arg-type]


@needs_vm
def test_installed_kernel_unpacks_to_a_pvh_elf(tmp_path: Path) -> None:
    kernel = vm.find_kernel()
    payload = vm.bzimage_payload(kernel.vmlinuz.read_bytes())
    assert payload is not None
    elf = vm.decompress_kernel(payload)
    if elf is None:
        pytest.skip(f"{kernel.vmlinuz}: compression not unpacked here; the bzImage is booted")
    assert vm.is_pvh_elf(elf)
    assert not vm.is_pvh_elf(payload)
