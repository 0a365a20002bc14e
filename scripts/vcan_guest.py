"""Run a command on a kernel CAN bus: a Debian kernel booted under qemu, with vcan0 to vcan3 up.

This machine's kernel has no vcan module; Debian's kernel (``linux-image-amd64``) has,
and it boots under qemu in software emulation.  The guest is a busybox initramfs holding
the modules for virtio-9p and CAN; its init mounts the host's root over virtio-9p, chroots
into it, brings ``lo`` and ``vcan0`` up and runs the command in the current directory, so
the guest sees the same files, the same venv and the same Python as the host.  Python
runs some 50x slower there: the guest is for behaviour (filters, echo, timestamps, errors,
lockstep equality), never for timing.

    python -m scripts.vcan_guest [--install] [--timeout S] -- COMMAND ...

The command's exit code is this script's.  A guest that cannot start is one line on
stderr and exit 3 (``--install`` first installs the packages with apt when missing):
qemu-system-x86, linux-image-amd64, busybox-static.
"""

from __future__ import annotations

import argparse
import os
import re
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from scripts._args import parse

PACKAGES = ("qemu-system-x86", "linux-image-amd64", "busybox-static")
MODULES = ("virtio_pci", "9pnet_virtio", "9p", "can", "can-raw", "vcan", "vxcan")  # vxcan: a tunnel pair
EXIT_MARK = "vcan-guest: exit "

INIT = """#!/bin/busybox sh
/bin/busybox --install -s /bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
for m in $(cat /modules.order); do insmod "/modules/$m" || echo "vcan-guest: insmod $m failed"; done
run=$(sed -n 's/.*vcan.run=\\([^ ]*\\).*/\\1/p' /proc/cmdline)
if mount -t 9p -o trans=virtio,version=9p2000.L,msize=262144,cache=loose hostroot /host; then
  mount -t proc proc /host/proc
  mount -t sysfs sys /host/sys
  mount -t devtmpfs dev /host/dev
  mkdir -p /host/dev/shm /host/dev/pts
  mount -t tmpfs -o size=1g tmp /host/dev/shm
  mount -t devpts pts /host/dev/pts
  chroot /host /bin/sh "$run"
  echo "vcan-guest: exit $?"
else
  echo "vcan-guest: cannot mount the host's root over virtio-9p"
fi
sync
poweroff -f
"""

# runs in the chroot, the host's own /bin/sh
RUN = """set -u
ip link set lo up
# the CAN FD MTU (72): classic sockets still see classic frames, FD sockets FD ones too;
# four buses, as a quadruped's (vcan0 the tests' own, vcan1 to vcan3 for several buses)
for n in 0 1 2 3; do
  ip link add dev vcan$n type vcan && ip link set vcan$n mtu 72 && ip link set up vcan$n \
    || echo "vcan-guest: vcan$n did not come up"
done
export TMPDIR=/dev/shm HOME={home} PATH={path} FRICTION_DRIVE_VCAN=required PYTHONDONTWRITEBYTECODE=1
cd {cwd}
{command}
"""


class GuestError(Exception):
    """The guest cannot start; the message says why."""


def kernel() -> tuple[Path, Path]:
    """The newest Debian kernel image in /boot and its modules folder."""
    images = sorted(Path("/boot").glob("vmlinuz-*"))
    for image in reversed(images):
        version = image.name.removeprefix("vmlinuz-")
        modules = Path("/lib/modules") / version
        if (modules / "modules.dep").exists():
            return image, modules
    raise GuestError("no kernel with modules in /boot and /lib/modules: apt-get install linux-image-amd64")


def module_order(modules: Path, wanted: tuple[str, ...]) -> list[Path]:
    """``wanted`` and what each depends on, dependencies first (from modules.dep)."""
    deps: dict[str, list[str]] = {}
    for line in (modules / "modules.dep").read_text().splitlines():
        target, _, rest = line.partition(":")
        deps[target] = rest.split()
    by_name = {re.sub(r"\.ko(\..*)?$", "", Path(t).name).replace("_", "-"): t for t in deps}
    builtin = (modules / "modules.builtin").read_text() if (modules / "modules.builtin").exists() else ""
    order: list[str] = []

    def visit(path: str) -> None:
        for dep in deps.get(path, []):
            visit(dep)
        if path not in order:
            order.append(path)

    for name in wanted:
        key = name.replace("_", "-")
        if key not in by_name:
            if re.search(rf"/{re.escape(name)}\.ko", builtin.replace("-", "_")) or re.search(
                rf"/{re.escape(key)}\.ko", builtin
            ):
                continue  # built into the kernel
            raise GuestError(f"kernel module {name} not found under {modules}")
        visit(by_name[key])
    return [modules / p for p in order]


def build_initramfs(modules: Path, out: Path) -> None:
    busybox = shutil.which("busybox")
    if busybox is None:
        raise GuestError("busybox not found: apt-get install busybox-static")
    root = out.parent / "initramfs"
    for folder in ("bin", "modules", "proc", "sys", "dev", "host"):
        (root / folder).mkdir(parents=True)
    shutil.copy2(busybox, root / "bin" / "busybox")
    names = []
    for path in module_order(modules, MODULES):
        name = re.sub(r"\.ko(\..*)?$", ".ko", path.name)
        data = path.read_bytes()
        if path.suffix == ".xz":
            import lzma

            data = lzma.decompress(data)
        elif path.suffix == ".zst":
            data = subprocess.run(["zstd", "-dc", str(path)], capture_output=True, check=True).stdout
        (root / "modules" / name).write_bytes(data)
        names.append(name)
    (root / "modules.order").write_text("\n".join(names) + "\n")
    (root / "init").write_text(INIT)
    (root / "init").chmod(0o755)
    files = sorted(str(p.relative_to(root)) for p in root.rglob("*"))
    with out.open("wb") as f:
        cpio = subprocess.run(
            ["cpio", "-o", "-H", "newc", "--quiet"],
            input="\n".join(files).encode(),
            cwd=root,
            stdout=subprocess.PIPE,
            check=True,
        )
        f.write(cpio.stdout)


def install() -> None:
    missing = [p for p in PACKAGES if subprocess.run(["dpkg", "-s", p], capture_output=True).returncode]
    if not missing:
        return
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for cmd in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", *missing]):
        done = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if done.returncode:
            tail = (done.stderr or done.stdout).strip().splitlines()
            raise GuestError(f"{' '.join(cmd[:2])} {' '.join(missing)} failed: {tail[-1] if tail else ''}")


def run(command: list[str], timeout: float, memory_mb: int = 3072) -> int:
    qemu = shutil.which("qemu-system-x86_64")
    if qemu is None:
        raise GuestError("qemu-system-x86_64 not found: apt-get install qemu-system-x86 (or --install)")
    image, modules = kernel()
    with tempfile.TemporaryDirectory(prefix="vcan-guest-") as tmp:
        work = Path(tmp)
        initrd = work / "initrd.cpio"
        build_initramfs(modules, initrd)
        script = work / "run.sh"
        script.write_text(
            RUN.format(
                home=shlex.quote(os.environ.get("HOME", "/root")),
                path=shlex.quote(os.environ.get("PATH", "/usr/bin:/bin")),
                cwd=shlex.quote(os.getcwd()),
                command=shlex.join(command),
            )
        )
        args = [
            qemu,
            "-accel",
            "tcg",
            "-cpu",
            "max",
            "-m",
            str(memory_mb),
            "-smp",
            "2",
            "-nographic",
            "-no-reboot",
            "-nic",
            "none",
            "-kernel",
            str(image),
            "-initrd",
            str(initrd),
            "-append",
            f"console=ttyS0 quiet loglevel=3 panic=-1 vcan.run={script}",
            "-fsdev",
            "local,id=r,path=/,security_model=passthrough,multidevs=remap",
            "-device",
            "virtio-9p-pci,fsdev=r,mount_tag=hostroot",
        ]
        started = time.monotonic()
        proc = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        assert proc.stdout is not None
        code: int | None = None
        said: list[str] = []
        try:
            for line in proc.stdout:
                line = line.rstrip("\r\n")
                if line.startswith(EXIT_MARK):
                    code = int(line[len(EXIT_MARK) :])
                    continue
                said.append(line)
                print(line, flush=True)
                if time.monotonic() - started > timeout:
                    raise subprocess.TimeoutExpired(args, timeout)
            proc.wait(timeout=max(1.0, timeout - (time.monotonic() - started)))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise GuestError(f"the guest did not finish within {timeout:g} s") from None
        if code is None:
            last = next((s for s in reversed(said) if s.strip()), "")
            raise GuestError(
                f"the guest ended without running the command (qemu exit {proc.returncode}): {last}"
            )
        print(f"vcan-guest: the command exited {code} after {time.monotonic() - started:.0f} s", flush=True)
        return code


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--install", action="store_true", help="apt-get install what is missing first")
    parser.add_argument("--timeout", type=float, default=290.0, help="seconds for boot and command")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND ...")
    args = parse(parser, argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("no command given (-- COMMAND ...)")
    try:
        if args.install:
            install()
        return run(command, args.timeout)
    except (GuestError, OSError, subprocess.CalledProcessError) as exc:
        print(f"vcan-guest: error: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    sys.exit(main())
