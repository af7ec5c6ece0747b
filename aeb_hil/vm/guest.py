"""Running QEMU: the command line, the supervisor, the guest's exit code."""

from __future__ import annotations

import contextlib
import ctypes
import os
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import BinaryIO

from aeb_hil.bus.errors import HilError
from aeb_hil.vm.config import (
    CONSOLE_TAIL_LINES,
    CTL_TAG,
    DEFAULT_CPUS,
    DEFAULT_MEMORY_MIB,
    DEFAULT_TIMEOUT_S,
    GUEST_DEFAULT_OUT,
    KERNEL_ARGS,
    KILL_GRACE_S,
    OUT_PORT_NAME,
    OUT_TAG,
    POLL_S,
    PR_SET_PDEATHSIG,
    QUIET_ARGS,
    RELAY_JOIN_S,
    ROOT_TAG,
    VmConfig,
    VmResult,
    _run_counter,
)
from aeb_hil.vm.initramfs import (
    build_initramfs,
    guest_environment,
    init_script,
    resolve_command,
    stage2_script,
)
from aeb_hil.vm.kernel import (
    boot_image,
    find_busybox,
    find_kernel,
    find_qemu,
)


# --- running QEMU ----------------------------------------------------------------------------
def qemu_command(
    qemu: Path,
    kernel: Path,
    initrd: Path,
    console_log: Path,
    ctl_dir: Path,
    out_dir: Path | None,
    config: VmConfig,
    name: str,
) -> list[str]:
    """The QEMU command line of one run."""
    append = [*KERNEL_ARGS, *(() if config.verbose else QUIET_ARGS)]
    accel = "tcg,thread=multi" if config.accel == "tcg" else "kvm"
    cpu = "max" if config.accel == "tcg" else "host"
    cmd = [
        str(qemu),
        "-name", name,
        "-machine", "q35",
        "-accel", accel,
        "-cpu", cpu,
        "-smp", str(config.cpus),
        "-m", str(config.memory_mib),
        "-nodefaults", "-no-user-config", "-display", "none", "-vga", "none",
        "-monitor", "none", "-no-reboot",
        "-kernel", str(kernel),
        "-initrd", str(initrd),
        "-append", " ".join(append),
        "-chardev", f"file,id=console,path={console_log}",
        "-serial", "chardev:console",
        "-device", "virtio-serial-pci",
        "-chardev", "stdio,id=cmdout,signal=off",
        "-device", f"virtserialport,chardev=cmdout,name={OUT_PORT_NAME}",
        *_share("root", Path("/"), ROOT_TAG, readonly=True),
        *_share("ctl", ctl_dir, CTL_TAG, readonly=False),
    ]  # fmt: skip
    if out_dir is not None:
        cmd += _share("out", out_dir, OUT_TAG, readonly=False)
    return cmd


def _share(ident: str, path: Path, tag: str, *, readonly: bool) -> list[str]:
    # multidevs=remap: the host's / spans several file systems; without it inode numbers
    # could collide in the guest (and cache=loose would mix files up)
    fsdev = f"local,id={ident},path={path},security_model=none,multidevs=remap"
    if readonly:
        fsdev += ",readonly=on"
    return ["-fsdev", fsdev, "-device", f"virtio-9p-pci,fsdev={ident},mount_tag={tag}"]


def _die_with_parent() -> None:
    """In the QEMU child before exec: get SIGKILL when the parent (hil) dies, however it dies."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def _relay(source: BinaryIO, sink: BinaryIO | None) -> None:
    """Copy the guest command's output to ``sink`` as it comes (flushed per chunk)."""
    fd = source.fileno()
    while chunk := os.read(fd, 65536):
        if sink is None:
            continue
        try:
            sink.write(chunk)
            sink.flush()
        except (OSError, ValueError):  # a closed host stdout must not stop the guest
            sink = None


def _stop(proc: subprocess.Popen[bytes]) -> None:
    if proc.poll() is not None:
        return
    proc.terminate()
    try:
        proc.wait(KILL_GRACE_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _tail(path: Path, lines: int = CONSOLE_TAIL_LINES) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    kept = [
        line for line in text.replace("\r", "").splitlines() if "terminating on signal" not in line
    ]
    return "\n".join(kept[-lines:])  # (QEMU's note that we stopped it says nothing new)


def run_vm(
    argv: Sequence[str],
    config: VmConfig | None = None,
    *,
    stdout: BinaryIO | None = None,
    stderr: BinaryIO | None = None,
) -> VmResult:
    """Run ``argv`` in a fresh guest with ``vcan0`` up; return its exit code and timings.

    The command's stdout and stderr go to ``stdout`` (default: this process's stdout) as they
    come; diagnostics (console log tail on failure, ``--verbose`` output) go to ``stderr``
    (default: this process's stderr). Raises :class:`HilError` when something is missing, the
    guest cannot start the command, vcan0 cannot be set up (unless ``keep_going``) or the run
    times out. QEMU is stopped on any exception, KeyboardInterrupt included.
    """
    if not argv:
        raise HilError("vm: no command given (hil vm -- COMMAND [ARGS...])")
    config = config or VmConfig()
    sink = stdout if stdout is not None else sys.stdout.buffer
    diag = stderr if stderr is not None else sys.stderr.buffer
    qemu = find_qemu()
    kernel = find_kernel(config.kernel)
    busybox = find_busybox()
    cwd = (config.cwd or Path.cwd()).resolve()
    out_dir = config.out_dir.resolve() if config.out_dir is not None else None
    if out_dir is not None:
        if out_dir == Path("/"):
            raise HilError("vm: the results directory cannot be /")
        out_dir.mkdir(parents=True, exist_ok=True)
    guest_out = str(out_dir) if out_dir is not None else GUEST_DEFAULT_OUT
    env = guest_environment(guest_out, extra=config.extra_env)
    with tempfile.TemporaryDirectory(prefix="aeb-hil-vm-") as tmp:
        work = Path(tmp)
        ctl = work / "ctl"
        ctl.mkdir()
        command = resolve_command(argv, env["PATH"])
        (ctl / "stage2.sh").write_text(stage2_script(command, env, str(cwd)))
        init = init_script(str(out_dir) if out_dir else None, str(busybox), config.keep_going)
        initrd = work / "initramfs.cpio"
        initrd.write_bytes(build_initramfs(kernel, busybox, init))
        image = boot_image(kernel, scratch=work)
        console = work / "console.log"
        name = f"aeb-hil-vm-{os.getpid()}-{next(_run_counter)}"
        cmd = qemu_command(qemu, image, initrd, console, ctl, out_dir, config, name)
        qemu_log = work / "qemu.log"
        result = _supervise(cmd, config, ctl, console, qemu_log, sink, diag, argv)
        if config.verbose:
            diag.write(console.read_bytes().replace(b"\r", b""))
            diag.flush()
        return result


def _supervise(
    cmd: list[str],
    config: VmConfig,
    ctl: Path,
    console: Path,
    qemu_log: Path,
    sink: BinaryIO,
    diag: BinaryIO,
    argv: Sequence[str],
) -> VmResult:
    started = time.monotonic()
    deadline = started + config.timeout_s
    boot_s = float("nan")
    with qemu_log.open("wb") as log:
        proc = subprocess.Popen(
            cmd,
            # a pipe held open until the end: on EOF of its stdin QEMU would close the stdio
            # chardev, and the guest's writes to a closed port block forever
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=log,
            start_new_session=True,  # Ctrl-C reaches hil, which stops QEMU itself
            preexec_fn=_die_with_parent,
        )
    assert proc.stdout is not None
    relay = threading.Thread(target=_relay, args=(proc.stdout, sink), name="vm-relay", daemon=True)
    relay.start()
    try:
        while proc.poll() is None:
            now = time.monotonic()
            if now >= deadline:
                _stop(proc)
                relay.join(RELAY_JOIN_S)
                if config.verbose or boot_s != boot_s:  # never started: say why
                    _show(diag, "guest console", _tail(console))
                    _show(diag, "qemu", _tail(qemu_log))
                raise HilError(
                    f"vm: {shlex.join(argv)[:80]} timed out after {config.timeout_s:g} s"
                )
            if boot_s != boot_s and (ctl / "started").exists():  # NaN: not seen yet
                boot_s = now - started
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(min(POLL_S, max(0.0, deadline - now)))
    finally:
        _stop(proc)
        relay.join(RELAY_JOIN_S)
        proc.stdout.close()
        if proc.stdin is not None:
            proc.stdin.close()
    total_s = time.monotonic() - started
    if boot_s != boot_s and (ctl / "started").exists():
        boot_s = total_s
    failed = ctl / "setup_failed"
    code_file = ctl / "exit_code"
    if failed.exists() and not (config.keep_going and code_file.exists()):
        _show(diag, "guest setup log", failed.read_text(errors="replace"))
        first = next(iter(failed.read_text(errors="replace").splitlines()), "").strip()
        raise HilError(f"vm: vcan0 setup failed in the guest: {first or 'see the log above'}")
    if not code_file.exists():
        _show(diag, "guest console", _tail(console))
        _show(diag, "qemu", _tail(qemu_log))
        raise HilError(
            f"vm: the guest ended without running the command (QEMU exit status {proc.returncode})"
        )
    text = code_file.read_text().strip()
    if not text.isdigit():
        raise HilError(f"vm: bad exit code from the guest: {text!r}")
    return VmResult(exit_code=int(text), boot_s=boot_s, total_s=total_s)


def _show(diag: BinaryIO, title: str, text: str) -> None:
    if not text.strip():
        return
    diag.write(f"--- {title} ---\n{text.rstrip()}\n".encode())
    diag.flush()


def run_in_vm(
    argv: Sequence[str],
    timeout_s: float = DEFAULT_TIMEOUT_S,
    *,
    memory_mib: int = DEFAULT_MEMORY_MIB,
    cpus: int = DEFAULT_CPUS,
    keep_going: bool = False,
    out_dir: Path | None = None,
    cwd: Path | None = None,
    extra_env: Mapping[str, str] | None = None,
    kernel: Path | None = None,
    accel: str = "tcg",
    stdout: BinaryIO | None = None,
) -> int:
    """Run ``argv`` next to a real ``vcan0`` in a QEMU guest and return its exit code."""
    config = VmConfig(
        timeout_s=timeout_s,
        memory_mib=memory_mib,
        cpus=cpus,
        keep_going=keep_going,
        out_dir=out_dir,
        cwd=cwd,
        extra_env=tuple((extra_env or {}).items()),
        kernel=kernel,
        accel=accel,
    )
    return run_vm(argv, config, stdout=stdout).exit_code
