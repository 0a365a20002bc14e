"""The wheel's per-sample modules, compiled by mypyc from the same typed source.

Everything else about the package is in pyproject.toml.  The modules below are the ones
every tick, every emulated sample and every offline step runs through; mypyc turns each
into a C extension that Python imports ahead of the ``.py`` beside it, with the same
behaviour (the test suite runs on both builds).  What is not listed stays interpreted.

- ``FRICTION_DRIVE_PURE=1`` builds a pure-Python wheel (any platform, no compiler).
- An editable install (``pip install -e .``) is always pure, so that an edited ``.py``
  is what runs; ``python scripts/compiled_tree.py DIR`` makes a compiled copy of the tree.
- Where the C compiler fails, the build says so in one line and goes on pure.

Beside them, ``KERNELS``: C written by hand where mypyc cannot help (numpy arrays in a
loop), each with a Python twin that runs where it is not built.
"""

from __future__ import annotations

import os
import sys
from typing import Any

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

# each with why it runs every sample (docs/compiled-build.md says the rules this imposes)
COMPILED = [
    # the numerical core: the observer, the law, the reference, the timeline of applied torques
    "drive/core/controller.py",
    "drive/core/encoder.py",
    "drive/core/envelope.py",
    "drive/core/excitation.py",
    "drive/core/hydraulic_observer.py",
    "drive/core/laws.py",
    "drive/core/observer.py",
    "drive/core/reference.py",
    "drive/core/terms.py",
    "drive/core/timeline.py",
    "drive/core/units.py",
    # every frame in and out: the profiles, drive time, E2E checks, the message codecs
    "drive/protocol/profiles/cia402.py",
    "drive/protocol/drivetime.py",
    "drive/protocol/e2e.py",
    "drive/protocol/message.py",
    "drive/protocol/profiles/mit.py",
    "drive/protocol/profiles/moteus.py",
    "drive/protocol/profiles/odrive.py",
    "drive/protocol/profile.py",
    "drive/protocol/profiles/builtin.py",
    "drive/protocol/replies.py",
    # the tick: the loop, its clocks, each axis, the supervisor, the per-tick statistics
    "drive/runtime/axis.py",
    "drive/runtime/clocks.py",
    "drive/runtime/lanes.py",
    "drive/runtime/loop.py",
    "drive/runtime/port.py",
    "drive/runtime/stats.py",
    "drive/runtime/streaming.py",
    "drive/runtime/supervisor.py",
    # the emulated drive's sample: its node, command gate, protocol sides and plants
    "emulator/drives/cia402.py",
    "emulator/drives/command_gate.py",
    "emulator/drives/measured.py",
    "emulator/drives/mit.py",
    "emulator/drives/moteus.py",
    "emulator/drives/node.py",
    "emulator/drives/side.py",
    "emulator/drives/builtin.py",
    "emulator/drives/odrive.py",
    "emulator/plants/axis.py",
    "emulator/plants/base.py",
    "emulator/plants/coulomb.py",
    "emulator/plants/expint.py",
    "emulator/plants/hydraulic.py",
    "emulator/plants/lugre.py",
    # the in-process bus's wire, asked at every frame in lockstep
    "emulator/bus/wire.py",
    # the offline closed loop, a step a sample
    "emulator/offline/simulate.py",
    # a log read for tuning and reports, a frame at a time
    "drive/tuning/logpipe.py",
    "drive/tuning/traffic.py",
]

# no fused multiply-add: it would round otherwise than Python's and numpy's multiply, add
STRICT_FLOAT = ["/fp:precise"] if sys.platform == "win32" else ["-O3", "-ffp-contract=off"]
KERNELS = [
    # the replay of a tuning grid: the observer over a log for a hundred candidates (its
    # twin: the numpy path of drive/tuning/replay.py's replay_many)
    ("drive.tuning._replay_kernel", "drive/tuning/_replay_kernel.c"),
]


class OptionalBuildExt(build_ext):
    """build_ext that leaves the package pure where the C compiler fails."""

    def run(self) -> None:
        try:
            super().run()
        except Exception as exc:  # the compiler missing or failing: the .py files still work
            # none of what was built stays: a module whose shared library is missing would
            # not import at all
            for path in self.get_outputs():
                if os.path.exists(path):
                    os.remove(path)
            self.extensions = []
            print(f"friction-drive: not compiled ({type(exc).__name__}: {exc}); the wheel is pure Python")


# the commands that build the package's files; the metadata steps and an editable
# install (editable_wheel) need no extension
BUILDS = {"bdist_wheel", "build_ext", "build", "install"}


def ext_modules() -> list[Any]:
    kernels = [Extension(name, [source], extra_compile_args=STRICT_FLOAT) for name, source in KERNELS]
    if "sdist" in sys.argv[1:]:  # the sdist carries the hand-written C: a wheel built from it compiles it
        return kernels
    if os.environ.get("FRICTION_DRIVE_PURE") == "1" or not BUILDS & set(sys.argv[1:]):
        return []
    try:
        from mypyc.build import mypycify
    except ImportError:  # a build without its build requirements (--no-build-isolation)
        print("friction-drive: mypyc is not installed; the wheel is pure Python")
        return []
    # the build's own environment holds mypy and numpy (whose array types the core's
    # signatures use) but not the other dependencies, so it reads no config and takes their
    # types as unknown (the project's strict check is CI's, on the source)
    try:
        compiled = mypycify(["--config-file=", "--ignore-missing-imports", *COMPILED], opt_level="3")
    except SystemExit:  # mypyc printed its type errors above and gave up
        print("friction-drive: mypyc refused the modules (its errors above); the wheel is pure Python")
        return []
    return [*compiled, *kernels]


setup(ext_modules=ext_modules(), cmdclass={"build_ext": OptionalBuildExt})
