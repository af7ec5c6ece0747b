"""What the guest boots: QEMU, a kernel with its modules, busybox; the image QEMU loads."""

from __future__ import annotations

import gzip
import lzma
import os
import re
import shutil
import subprocess
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path

from aeb_hil.bus.errors import HilError
from aeb_hil.vm.config import (
    BOOT_DIR,
    BUSYBOX_CANDIDATES,
    DEPS_HINT,
    MODULES_ROOT,
    QEMU_BINARY,
    KernelImage,
)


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
