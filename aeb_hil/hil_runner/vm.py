"""``hil vm``: run a command next to a real SocketCAN ``vcan0``, on a host kernel without CAN.

Many kernels have no SocketCAN (``CONFIG_CAN is not set``), among them those of many CI runners
(python-can issue #1479). ``hil vm -- COMMAND`` boots a stock Debian kernel under QEMU (software
emulation, TCG, unless ``--accel kvm``), shares the host's ``/`` read-only over 9p, creates
``vcan0`` inside and runs COMMAND there, in the host's current directory, with the host's tools and
virtual environment. The guest command's stdout and stderr stream to the host's stdout live; its
exit code is ``hil vm``'s exit code.

How a run goes (timings from a 2-core host under TCG, see docs/ci-vcan.md):

1. The host builds a tiny initramfs (about 3.7 MB, in milliseconds): a static busybox, an
   ``/init`` script and the kernel modules it loads (virtio-pci, virtio-console, 9p over virtio,
   overlayfs, can, can-raw, can-bcm, vcan), resolved with the kernel's own ``modules.dep`` and
   decompressed if the kernel ships ``.ko.xz``/``.ko.gz``/``.ko.zst``. It boots the kernel's
   uncompressed ELF through its PVH entry point (unpacked once into ``~/.cache/aeb-hil``), which
   saves the 3.5 s a bzImage spends decompressing itself under emulation.
2. QEMU boots (``q35``; the ``microvm`` machine hung about one boot in ten under TCG) with three
   9p shares: the host's ``/`` read-only (``cache=loose``: nothing on it changes during a run), a
   private read-write control directory (the guest scripts, the exit code) and the results
   directory (``--out``), read-write and mounted at its own host path. The kernel console (quiet)
   goes to a log file; the command's output has a virtio serial port of its own, so kernel noise
   never mixes with it and binary output passes unchanged.
3. ``/init`` loads the modules, brings up ``lo`` and ``vcan0`` (``ip link add dev vcan0 type
   vcan``), mounts the host's ``/``, puts tmpfs overlays on ``/etc /var /root /tmp`` (writes land
   in guest memory) and ``switch_root``s into it (a plain ``chroot`` breaks the kernel's module
   autoloading: ``socket(AF_CAN)`` then fails with errno 97). The host's ``/lib/modules`` is then
   the guest's, so ``modprobe`` and autoloading work as usual.
4. COMMAND runs with a clean environment (:func:`guest_environment`): the host's ``PATH`` with the
   virtual environment's ``bin`` first, ``HOME=/root`` and ``TMPDIR=/tmp`` (tmpfs),
   ``PYTHONDONTWRITEBYTECODE=1``, ``PYTHONUNBUFFERED=1``, ``AEB_HIL_IN_VM=1``,
   ``AEB_HIL_VM_OUT`` (the writable results directory), ``PYTEST_ADDOPTS=-p no:cacheprovider`` and
   ``HYPOTHESIS_STORAGE_DIRECTORY=/tmp/.hypothesis`` (the tree is read-only). Then the guest powers
   itself off and the host reads the exit code.

The host waits at most ``--timeout`` seconds (boot included), kills QEMU on timeout, on SIGINT,
SIGTERM or SIGHUP, and QEMU dies with its parent (``PR_SET_PDEATHSIG``) even if ``hil`` is killed
outright, so no QEMU is ever left behind.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gzip
import itertools
import lzma
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import BinaryIO

from aeb_hil.hil_runner.errors import HilError

QEMU_BINARY = "qemu-system-x86_64"
DEPS_HINT = "install it with tools/vm-deps.sh"
BOOT_DIR = Path("/boot")
MODULES_ROOT = Path("/lib/modules")
BUSYBOX_CANDIDATES = (Path("/bin/busybox"), Path("/usr/bin/busybox"), Path("/sbin/busybox"))
VCAN_CHANNEL = "vcan0"

# Defaults of `hil vm`. 2 vCPUs: two bus processes run side by side (the host has 2 cores);
# 2 GiB: the guest's tmpfs overlays and Python processes live in guest memory.
DEFAULT_TIMEOUT_S = 900.0
DEFAULT_MEMORY_MIB = 2048
DEFAULT_CPUS = 2
MIN_MEMORY_MIB = 256  # the Debian kernel plus the initramfs and a Python process

#: loaded by /init before the host's / is mounted (dependencies are added from modules.dep)
INITRAMFS_MODULES = ("virtio_pci", "virtio_console", "9pnet_virtio", "9p", "overlay")
#: loaded by /init too, before vcan0 is made (can_bcm: python-can's send_periodic)
GUEST_CAN_MODULES = ("can", "can_raw", "can_bcm", "vcan")

# 9p: 9p2000.L for POSIX semantics; msize 256 KiB (the 6.1 kernel's virtio transport allows up to
# about 500 KB; the 8 KiB default makes every read a round trip); cache=loose on the read-only
# root only (no coherence needed), no cache on the read-write shares (the host reads them after).
NINEP_OPTIONS = "trans=virtio,version=9p2000.L,msize=262144"
ROOT_TAG = "aebroot"
CTL_TAG = "aebctl"
OUT_TAG = "aebout"
OUT_PORT_NAME = "aeb.out"  # virtio serial port of the command's stdout+stderr
GUEST_CTL_DIR = "/run/aeb-hil/ctl"
GUEST_DEFAULT_OUT = GUEST_CTL_DIR + "/out"
GUEST_HOSTNAME = "aeb-hil-vm"

# Kernel command line: quiet (the console is a log file anyway), power off instead of rebooting
# on a panic (with -no-reboot QEMU then exits), no keyboard/mouse probing, no Spectre
# mitigations (a throw-away guest; they cost time under emulation).
KERNEL_ARGS = (
    "console=ttyS0",
    "panic=-1",
    "mitigations=off",
    "i8042.noaux",
    "i8042.nokbd",
    "8250.nr_uarts=1",
    "random.trust_cpu=on",
)
QUIET_ARGS = ("quiet", "loglevel=0")

#: host variables passed to the guest command as they are (when set)
PASSTHROUGH_ENV = (
    "TERM",
    "TZ",
    "LANG",
    "LC_ALL",
    "LC_CTYPE",
    "CI",
    "GITHUB_ACTIONS",
    "GITLAB_CI",
    "PYTHONPATH",
    "PYTHONHASHSEED",
    "PYTHONWARNINGS",
    "NO_COLOR",
    "FORCE_COLOR",
    "PY_COLORS",
)
STANDARD_PATH = ("/usr/local/sbin", "/usr/local/bin", "/usr/sbin", "/usr/bin", "/sbin", "/bin")
PYTEST_NO_CACHE = "-p no:cacheprovider"

KILL_GRACE_S = 3.0  # QEMU exits at once on SIGTERM; SIGKILL after this
RELAY_JOIN_S = 5.0
POLL_S = 0.05
CONSOLE_TAIL_LINES = 25
PR_SET_PDEATHSIG = 1  # <linux/prctl.h>

_run_counter = itertools.count(1)


# --- configuration ---------------------------------------------------------------------------
@dataclass(frozen=True, slots=True)
class VmConfig:
    """How one guest is run. Defaults are those of ``hil vm``."""

    timeout_s: float = DEFAULT_TIMEOUT_S  # wall clock for the whole run, boot included
    memory_mib: int = DEFAULT_MEMORY_MIB
    cpus: int = DEFAULT_CPUS
    keep_going: bool = False  # run COMMAND even when vcan0 could not be set up
    out_dir: Path | None = None  # results directory (AEB_HIL_VM_OUT); None: a temporary one
    cwd: Path | None = None  # where COMMAND runs (a host path); None: the current directory
    extra_env: tuple[tuple[str, str], ...] = ()  # more NAME=VALUE for COMMAND
    kernel: Path | None = None  # None: the newest /boot/vmlinuz-* with its modules
    accel: str = "tcg"  # "tcg" (works everywhere) or "kvm" (fast, when /dev/kvm works)
    verbose: bool = False  # kernel messages on the console; console log on stderr after the run

    def __post_init__(self) -> None:
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0, got {self.timeout_s}")
        if self.memory_mib < MIN_MEMORY_MIB:
            raise ValueError(f"memory_mib must be >= {MIN_MEMORY_MIB}, got {self.memory_mib}")
        if self.cpus < 1:
            raise ValueError(f"cpus must be >= 1, got {self.cpus}")
        if self.accel not in ("tcg", "kvm"):
            raise ValueError(f"accel must be 'tcg' or 'kvm', got {self.accel!r}")
        for name, _ in self.extra_env:
            if not _ENV_NAME.fullmatch(name):
                raise ValueError(f"extra_env: not a variable name: {name!r}")


@dataclass(frozen=True, slots=True)
class VmResult:
    """What a guest run gave: the command's exit code and where the time went."""

    exit_code: int
    boot_s: float  # QEMU start until COMMAND started in the guest
    total_s: float  # QEMU start until QEMU exited


@dataclass(frozen=True, slots=True)
class KernelImage:
    """A bootable kernel and the module tree that belongs to it."""

    vmlinuz: Path
    version: str
    modules_dir: Path


_ENV_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


# --- finding what the guest needs ------------------------------------------------------------
def find_qemu() -> Path:
    """The QEMU binary, or a :class:`HilError` that says how to install it."""
    found = shutil.which(os.environ.get("AEB_HIL_QEMU", QEMU_BINARY))
    if found is None:
        raise HilError(f"{QEMU_BINARY} not found: {DEPS_HINT}")
    return Path(found)


def find_kernel(kernel: Path | None = None, boot_dir: Path | None = None) -> KernelImage:
    """``kernel`` (named ``vmlinuz-VERSION``), else the newest ``/boot/vmlinuz-*`` with modules."""
    modules_root = MODULES_ROOT
    if kernel is None and os.environ.get("AEB_HIL_VM_KERNEL"):
        kernel = Path(os.environ["AEB_HIL_VM_KERNEL"])
    if kernel is not None:
        if not kernel.is_file():
            raise HilError(f"kernel {kernel}: no such file")
        image = _kernel_image(kernel.resolve(), modules_root)
        if image is None:
            raise HilError(
                f"kernel {kernel}: need a file named vmlinuz-VERSION with "
                f"{modules_root}/VERSION/modules.dep"
            )
        return _readable(image)
    boot = boot_dir or BOOT_DIR
    images = [img for path in boot.glob("vmlinuz-*") if (img := _kernel_image(path, modules_root))]
    if not images:
        raise HilError(f"no kernel with modules in {boot} (vmlinuz-*): {DEPS_HINT}")
    images.sort(key=lambda img: _version_key(img.version))
    return _readable(images[-1])


def _kernel_image(path: Path, modules_root: Path) -> KernelImage | None:
    match = re.fullmatch(r"vmlinuz-(.+)", path.name)
    if not match or not path.is_file():
        return None
    version = match.group(1)
    modules_dir = modules_root / version
    if not (modules_dir / "modules.dep").is_file():
        return None
    return KernelImage(vmlinuz=path, version=version, modules_dir=modules_dir)


def _version_key(version: str) -> tuple[tuple[int, int | str], ...]:
    return tuple((0, int(p)) if p.isdigit() else (1, p) for p in re.split(r"[.\-+~]", version))


def _readable(image: KernelImage) -> KernelImage:
    if not os.access(image.vmlinuz, os.R_OK):
        raise HilError(
            f"cannot read {image.vmlinuz} (Ubuntu keeps kernels root-only): "
            f"sudo chmod 0644 {image.vmlinuz}"
        )
    return image


def find_busybox() -> Path:
    """A statically linked busybox (the initramfs has no C library)."""
    for path in BUSYBOX_CANDIDATES:
        if path.is_file() and _is_static_elf(path):
            return path
    raise HilError(f"no static busybox ({BUSYBOX_CANDIDATES[0]}): {DEPS_HINT}")


def _is_static_elf(path: Path) -> bool:
    """Whether ``path`` is a 64-bit little-endian ELF without a PT_INTERP (dynamic loader)."""
    with path.open("rb") as f:
        head = f.read(64)
        if head[:4] != b"\x7fELF" or head[4] != 2 or head[5] != 1:
            return False
        phoff = int.from_bytes(head[32:40], "little")
        phentsize = int.from_bytes(head[54:56], "little")
        phnum = int.from_bytes(head[56:58], "little")
        f.seek(phoff)
        table = f.read(phentsize * phnum)
    pt_interp = 3
    return all(
        int.from_bytes(table[i : i + 4], "little") != pt_interp
        for i in range(0, len(table), phentsize)
    )


# --- the kernel image QEMU boots -------------------------------------------------------------
# A bzImage decompresses itself in the guest: about 3.5 s of the boot under TCG for Debian's
# XZ-compressed kernel. The uncompressed ELF inside it boots directly through its PVH entry point
# (QEMU's -kernel takes an ELF with the XEN_ELFNOTE_PHYS32_ENTRY note), so the host unpacks it
# once (about 1 s) into a cache and boots that; without the note or with a compression Python
# cannot undo, the bzImage is booted as it is.
_PVH_NOTE = re.compile(rb"\x04\x00\x00\x00[\x04\x08]\x00\x00\x00\x12\x00\x00\x00Xen\x00")
_XZ_MAGIC = b"\xfd7zXZ\x00"
_GZIP_MAGIC = b"\x1f\x8b\x08"
_ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"


def bzimage_payload(data: bytes) -> bytes | None:
    """The compressed kernel inside a bzImage (boot protocol >= 2.08), or None."""
    if len(data) < 0x250 or data[0x202:0x206] != b"HdrS":  # dbc-ok: bzImage boot header offsets
        return None
    setup_sects = data[0x1F1] or 4  # dbc-ok
    start = (setup_sects + 1) * 512 + int.from_bytes(data[0x248:0x24C], "little")  # dbc-ok
    length = int.from_bytes(data[0x24C:0x250], "little")  # dbc-ok
    payload = data[start : start + length]
    return payload if len(payload) == length and length > 0 else None


def decompress_kernel(payload: bytes) -> bytes | None:
    """The ELF vmlinux of a bzImage payload (xz, gzip or, with the zstd tool, zstd), or None."""
    try:
        if payload.startswith(_XZ_MAGIC):
            return lzma.LZMADecompressor(format=lzma.FORMAT_XZ).decompress(payload)
        if payload.startswith(_GZIP_MAGIC):
            return zlib.decompressobj(16 + zlib.MAX_WBITS).decompress(payload)
        zstd = shutil.which("zstd")
        if payload.startswith(_ZSTD_MAGIC) and zstd is not None:
            done = subprocess.run([zstd, "-dc"], input=payload, capture_output=True, check=True)
            return done.stdout
    except (lzma.LZMAError, zlib.error, subprocess.CalledProcessError):
        return None
    return None


def is_pvh_elf(data: bytes) -> bool:
    """Whether ``data`` is an ELF kernel with a PVH entry point (bootable by QEMU's -kernel)."""
    return data.startswith(b"\x7fELF") and _PVH_NOTE.search(data) is not None


def boot_image(kernel: KernelImage, scratch: Path) -> Path:
    """What QEMU boots: the cached uncompressed PVH vmlinux when there is one, else the bzImage."""
    stat = kernel.vmlinuz.stat()
    key = f"vmlinux-{kernel.version}-{stat.st_size}-{stat.st_mtime_ns}"
    cache_home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    cached = cache_home / "aeb-hil" / key
    if cached.is_file():
        return cached
    if (cache_home / "aeb-hil" / f"{key}.bzimage").is_file():  # known not to unpack
        return kernel.vmlinuz
    payload = bzimage_payload(kernel.vmlinuz.read_bytes())
    elf = decompress_kernel(payload) if payload is not None else None
    usable = elf is not None and is_pvh_elf(elf)
    try:
        cached.parent.mkdir(parents=True, exist_ok=True)
        if not usable:
            (cache_home / "aeb-hil" / f"{key}.bzimage").touch()
            return kernel.vmlinuz
        assert elf is not None
        part = cached.with_name(f"{key}.{os.getpid()}.part")
        part.write_bytes(elf)
        part.replace(cached)  # atomic: a concurrent run sees all of it or nothing
        return cached
    except OSError:  # no writable cache: unpack for this run only
        if not usable:
            return kernel.vmlinuz
        assert elf is not None
        target = scratch / "vmlinux"
        target.write_bytes(elf)
        return target


# --- kernel modules --------------------------------------------------------------------------
def module_name(path: str) -> str:
    """``kernel/net/can/can-raw.ko.xz`` -> ``can_raw`` (modprobe's own normalisation)."""
    base = path.rsplit("/", 1)[-1]
    base = re.sub(r"\.ko(\.(xz|gz|zst))?$", "", base)
    return base.replace("-", "_")


def parse_modules_dep(text: str) -> dict[str, tuple[str, ...]]:
    """``modules.dep``: module path -> the paths it depends on."""
    deps: dict[str, tuple[str, ...]] = {}
    for line in text.splitlines():
        if ":" not in line:
            continue
        module, _, rest = line.partition(":")
        deps[module.strip()] = tuple(rest.split())
    return deps


def resolve_modules(
    wanted: Sequence[str], deps: Mapping[str, Sequence[str]], builtin: frozenset[str]
) -> list[str]:
    """Module paths to load, each after its dependencies; built-in modules are skipped."""
    by_name = {module_name(path): path for path in deps}
    order: list[str] = []
    seen: set[str] = set()

    def visit(path: str) -> None:
        if path in seen:
            return
        seen.add(path)
        for dep in deps.get(path, ()):
            visit(dep)
        order.append(path)

    for name in wanted:
        key = name.replace("-", "_")
        if key in builtin:
            continue
        if key not in by_name:
            raise HilError(f"kernel module {name} not found in modules.dep")
        visit(by_name[key])
    return order


def read_module(path: Path) -> bytes:
    """A module's ELF bytes (busybox insmod cannot load compressed modules)."""
    data = path.read_bytes()
    if path.name.endswith(".ko.xz"):
        return lzma.decompress(data)
    if path.name.endswith(".ko.gz"):
        return gzip.decompress(data)
    if path.name.endswith(".ko.zst"):
        zstd = shutil.which("zstd")
        if zstd is None:
            raise HilError(f"{path} is zstd-compressed and zstd is not installed")
        return subprocess.run([zstd, "-dc", str(path)], capture_output=True, check=True).stdout
    return data


def _builtin_modules(modules_dir: Path) -> frozenset[str]:
    builtin = modules_dir / "modules.builtin"
    if not builtin.is_file():
        return frozenset()
    return frozenset(module_name(line) for line in builtin.read_text().split())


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
    return f"""# written by hil_runner.vm: PID 1 of the guest, run by busybox sh; $1 = output port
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
    p.add_argument("command", nargs=argparse.REMAINDER, metavar="-- COMMAND [ARGS...]")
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
