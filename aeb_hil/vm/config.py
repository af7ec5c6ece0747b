"""Settings of a guest run (:class:`VmConfig`), its result, and the fixed facts of the guest."""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from pathlib import Path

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
