"""Run a command next to a real SocketCAN ``vcan0``, on a host kernel without CAN.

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

from aeb_hil.vm.config import (
    DEFAULT_CPUS,
    DEFAULT_MEMORY_MIB,
    DEFAULT_TIMEOUT_S,
    MIN_MEMORY_MIB,
    STANDARD_PATH,
    KernelImage,
    VmConfig,
    VmResult,
)
from aeb_hil.vm.guest import guest_environment, qemu_command, resolve_command, run_in_vm, run_vm
from aeb_hil.vm.initramfs import CpioWriter, build_initramfs, init_script, stage2_script
from aeb_hil.vm.kernel import (
    boot_image,
    bzimage_payload,
    decompress_kernel,
    find_busybox,
    find_kernel,
    find_qemu,
    is_pvh_elf,
    module_name,
    parse_modules_dep,
    resolve_modules,
)

__all__ = [
    "DEFAULT_CPUS",
    "DEFAULT_MEMORY_MIB",
    "DEFAULT_TIMEOUT_S",
    "MIN_MEMORY_MIB",
    "STANDARD_PATH",
    "CpioWriter",
    "KernelImage",
    "VmConfig",
    "VmResult",
    "boot_image",
    "build_initramfs",
    "bzimage_payload",
    "decompress_kernel",
    "find_busybox",
    "find_kernel",
    "find_qemu",
    "guest_environment",
    "init_script",
    "is_pvh_elf",
    "module_name",
    "parse_modules_dep",
    "qemu_command",
    "resolve_command",
    "resolve_modules",
    "run_in_vm",
    "run_vm",
    "stage2_script",
]
