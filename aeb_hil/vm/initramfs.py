"""The guest's tiny initramfs (a cpio archive built in memory) and the scripts it runs."""

from __future__ import annotations

import itertools
import os
import shlex
import shutil
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from aeb_hil.bus.errors import HilError
from aeb_hil.vm.config import (
    CTL_TAG,
    GUEST_CAN_MODULES,
    GUEST_CTL_DIR,
    GUEST_HOSTNAME,
    INITRAMFS_MODULES,
    NINEP_OPTIONS,
    OUT_PORT_NAME,
    OUT_TAG,
    PASSTHROUGH_ENV,
    PYTEST_NO_CACHE,
    ROOT_TAG,
    STANDARD_PATH,
    VCAN_CHANNEL,
    KernelImage,
)
from aeb_hil.vm.kernel import (
    _builtin_modules,
    module_name,
    parse_modules_dep,
    read_module,
    resolve_modules,
)


# --- initramfs -------------------------------------------------------------------------------
class CpioWriter:
    """A ``newc`` cpio archive (what the kernel unpacks as initramfs), written in memory."""

    def __init__(self) -> None:
        self._parts: list[bytes] = []
        self._ino = itertools.count(1)

    def _entry(
        self, name: str, mode: int, data: bytes = b"", rdev: tuple[int, int] = (0, 0)
    ) -> None:
        encoded = name.encode() + b"\0"
        fields = (
            next(self._ino),
            mode,
            0,
            0,
            1,
            0,
            len(data),
            0,
            0,
            rdev[0],
            rdev[1],
            len(encoded),
            0,
        )
        header = b"070701" + b"".join(b"%08X" % value for value in fields)
        self._parts += [header, encoded, _pad4(len(header) + len(encoded)), data, _pad4(len(data))]

    def directory(self, name: str, mode: int = 0o755) -> None:
        self._entry(name, 0o040000 | mode)

    def file(self, name: str, data: bytes, mode: int = 0o644) -> None:
        self._entry(name, 0o100000 | mode, data)

    def symlink(self, name: str, target: str) -> None:
        self._entry(name, 0o120777, target.encode())

    def char_device(self, name: str, major: int, minor: int, mode: int = 0o600) -> None:
        self._entry(name, 0o020000 | mode, rdev=(major, minor))

    def getvalue(self) -> bytes:
        self._entry("TRAILER!!!", 0)
        return b"".join(self._parts)


def _pad4(length: int) -> bytes:
    return b"\0" * (-length % 4)


def build_initramfs(kernel: KernelImage, busybox: Path, init_script: str) -> bytes:
    """The initramfs: busybox, ``/init`` and the modules it loads (with their dependencies)."""
    deps = parse_modules_dep((kernel.modules_dir / "modules.dep").read_text())
    wanted = (*INITRAMFS_MODULES, *GUEST_CAN_MODULES)
    order = resolve_modules(wanted, deps, _builtin_modules(kernel.modules_dir))
    cpio = CpioWriter()
    for name in ("bin", "sbin", "usr", "usr/bin", "usr/sbin", "dev", "proc", "sys", "newroot"):
        cpio.directory(name)
    cpio.directory("modules")
    cpio.char_device("dev/console", 5, 1)
    cpio.char_device("dev/null", 1, 3, mode=0o666)
    cpio.file("bin/busybox", busybox.read_bytes(), mode=0o755)
    cpio.symlink("bin/sh", "busybox")
    listing = []
    for index, rel in enumerate(order):
        name = f"{index:02d}-{module_name(rel)}.ko"
        cpio.file(f"modules/{name}", read_module(kernel.modules_dir / rel))
        listing.append(name)
    cpio.file("modules/order", ("\n".join(listing) + "\n").encode())
    cpio.file("init", init_script.encode(), mode=0o755)
    return cpio.getvalue()


# --- guest scripts ---------------------------------------------------------------------------
# Stage 1 runs in the initramfs (its busybox, everything in RAM): the modules, vcan0, the mounts.
# Stage 2 is PID 1 after switch_root into the host's / and runs the host's static busybox (no
# dependence on the host's /bin/sh); it only starts COMMAND and powers off. Power off is sysrq
# 'o' (needs no binary); should PID 1 ever exit, the kernel panics and panic=-1 with QEMU's
# -no-reboot ends QEMU too.
def init_script(out_path: str | None, busybox: str, keep_going: bool) -> str:
    """Stage 1 (busybox, in the initramfs): modules, vcan0, mounts, then switch_root."""
    q = shlex.quote
    out_mount = ""
    if out_path is not None:
        out_mount = (
            f"mkdir -p /newroot{q(out_path)} 2>/dev/null\n"
            f"mount -t 9p -o {NINEP_OPTIONS} {OUT_TAG} /newroot{q(out_path)} "
            f'|| fail "mount results directory {out_path}"\n'
        )
    setup_failed = ": running the command anyway (--keep-going)" if keep_going else "off"
    return f"""#!/bin/sh
/bin/busybox --install -s
CTL=/newroot{GUEST_CTL_DIR}
off() {{ sync; echo o > /proc/sysrq-trigger; sleep 30; exit 1; }}
fail() {{
    echo "aeb-hil init: $*"
    [ -d "$CTL" ] && echo "$*" >> "$CTL/boot_failed"
    off
}}
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev || fail "mount devtmpfs"
hostname {GUEST_HOSTNAME}
for m in $(cat /modules/order); do insmod "/modules/$m" || fail "insmod $m"; done
mount -t 9p -o ro,cache=loose,{NINEP_OPTIONS} {ROOT_TAG} /newroot || fail "mount host /"
mount -t tmpfs -o mode=0755 tmpfs /newroot/run || fail "tmpfs on /run"
mkdir -p "$CTL" /newroot/run/aeb-hil/ovl
mount -t 9p -o {NINEP_OPTIONS} {CTL_TAG} "$CTL" || fail "mount control share"
# vcan0: busybox ip, else the host's ip (iproute2) in a chroot (no module loading needed here)
hostip() {{ chroot /newroot /bin/sh -c 'PATH=/usr/sbin:/usr/bin:/sbin:/bin exec ip "$@"' ip "$@"; }}
vcan() {{ ip link add dev {VCAN_CHANNEL} type vcan || hostip link add dev {VCAN_CHANNEL} type vcan
}}
if ! {{ ip link set lo up && vcan && ip link set {VCAN_CHANNEL} up; }} > "$CTL/setup.log" 2>&1; then
    cp "$CTL/setup.log" "$CTL/setup_failed"
    {setup_failed}
fi
for d in etc var root tmp; do
    o=/newroot/run/aeb-hil/ovl/$d
    mkdir -p $o/upper $o/work
    [ $d = tmp ] && chmod 1777 $o/upper
    [ $d = root ] && chmod 0700 $o/upper
    mount -t overlay overlay -o lowerdir=/newroot/$d,upperdir=$o/upper,workdir=$o/work \\
        /newroot/$d || fail "overlay on /$d"
done
{out_mount}mount --move /dev /newroot/dev
mount --move /proc /newroot/proc
mount --move /sys /newroot/sys
mkdir -p /newroot/dev/shm /newroot/dev/pts
mount -t tmpfs -o mode=1777 tmpfs /newroot/dev/shm
mount -t devpts -o newinstance,ptmxmode=0666 devpts /newroot/dev/pts
[ -e /newroot/dev/ptmx ] || ln -s pts/ptmx /newroot/dev/ptmx
port=
for i in $(seq 200); do
    for p in /newroot/sys/class/virtio-ports/*; do
        [ "$(cat "$p/name" 2>/dev/null)" = {OUT_PORT_NAME} ] && port=/dev/${{p##*/}}
    done
    [ -n "$port" ] && [ -e "/newroot$port" ] && break
    sleep 0.05
done
[ -n "$port" ] || fail "no virtio port {OUT_PORT_NAME}"
exec switch_root /newroot {q(busybox)} sh {GUEST_CTL_DIR}/stage2.sh "$port"
fail "switch_root"
"""


def stage2_script(argv: Sequence[str], env: Mapping[str, str], cwd: str) -> str:
    """Stage 2 (PID 1 in the host's /, the host's busybox sh): run COMMAND, power off.

    ``argv[0]`` should be an absolute path (:func:`resolve_command`): busybox's shell would
    otherwise run its own applet of that name (``ip``, ``sleep``...) instead of the host's tool.
    """
    q = shlex.quote
    exports = "\n".join(f"    export {name}={q(value)}" for name, value in env.items())
    return f"""# written by aeb_hil.vm: PID 1 of the guest, run by busybox sh; $1 = output port
CTL={GUEST_CTL_DIR}
off() {{ sync; echo o > /proc/sysrq-trigger; sleep 30; exit 0; }}
if ! exec 3>"$1"; then
    echo "cannot open the output port $1" >> "$CTL/boot_failed"
    off
fi
set -- {" ".join(q(arg) for arg in argv)}
: > "$CTL/started"
(
    unset TERM HOME SHLVL OLDPWD PWD
{exports}
    mkdir -p "$TMPDIR"
    cd {q(cwd)} || exit 127
    exec "$@"
) </dev/null >&3 2>&3
echo "$?" > "$CTL/exit_code"
off
"""


def resolve_command(argv: Sequence[str], path: str) -> list[str]:
    """``argv`` with ``argv[0]`` made absolute along ``path`` (the guest sees the host's files)."""
    first = argv[0]
    if "/" in first:
        return list(argv)
    found = shutil.which(first, path=path)
    if found is None:
        raise HilError(f"vm: command not found: {first}")
    return [found, *argv[1:]]


def guest_environment(
    out_path: str,
    *,
    host_env: Mapping[str, str] | None = None,
    extra: Sequence[tuple[str, str]] = (),
    executable: str | None = None,
) -> dict[str, str]:
    """The environment of COMMAND in the guest (a clean one, not the host's)."""
    host = os.environ if host_env is None else host_env
    path = [p for p in host.get("PATH", "").split(":") if p]
    venv = _venv_bin(executable or sys.executable)
    if venv is not None and venv not in path:
        path.insert(0, venv)
    path += [p for p in STANDARD_PATH if p not in path]
    env = {name: host[name] for name in PASSTHROUGH_ENV if name in host}
    env.setdefault("LANG", "C.UTF-8")
    if venv is not None:
        env["VIRTUAL_ENV"] = str(Path(venv).parent)
    addopts = host.get("PYTEST_ADDOPTS", "")
    env.update(
        PATH=":".join(path),
        HOME="/root",
        USER="root",
        LOGNAME="root",
        TMPDIR="/tmp",
        PYTHONDONTWRITEBYTECODE="1",
        PYTHONUNBUFFERED="1",
        PYTEST_ADDOPTS=f"{addopts} {PYTEST_NO_CACHE}".strip(),
        # hypothesis keeps its example database in ./.hypothesis: read-only here
        HYPOTHESIS_STORAGE_DIRECTORY=host.get("HYPOTHESIS_STORAGE_DIRECTORY", "/tmp/.hypothesis"),
        AEB_HIL_IN_VM="1",
        AEB_HIL_VM_OUT=out_path,
    )
    env.update(extra)
    return env


def _venv_bin(executable: str) -> str | None:
    """The ``bin`` directory of the running virtual environment, if Python runs in one."""
    if sys.prefix == sys.base_prefix:
        return None
    return str(Path(executable).parent)
