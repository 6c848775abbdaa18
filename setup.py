"""The install-time build step: `pip install .` and `pip install -e .` compile the hits stage.

tracer/native/kernel.c becomes tracer/native/_kernel.so, a plain shared object for ctypes (not a
Python extension module: it has no PyInit and does not depend on Python's ABI). It is compiled by
the C compiler itself, with the exact flags below (not Python's own CFLAGS: -ffp-contract=off is
what keeps the images bit-identical to the float64 reference), and linked without libembree4:
its rtc* symbols stay undefined, and tracer/native loads the libembree4 of the embreex wheel with
RTLD_GLOBAL before it, so the build needs neither embreex nor Embree's headers (kernel.c declares
the part of Embree 4's C API it calls, in embree4.h); trace.c, camera.c and shade.c (the depth
loop, the camera's rays, the fused shading) are compiled into the same library. A generated
unit records the sources' SHA-256 (the units, then embree4.h, kernel.h and trace.h), so that a
source tree whose kernel changed after the build says so instead of running stale code.
tracer/native/scan.c (the NFF reader's tokenizer, no Embree) becomes _scan.so the same way, its
SHA-256 recorded as rf_scan_sha256.

The compiler is $CC, else cc, else gcc; with none, the install fails with the command that fixes
it. Everything else about the project is in pyproject.toml.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext
from setuptools.errors import CompileError, PlatformError

KERNEL = "tracer/native/kernel.c"
HEADER = "tracer/native/embree4.h"  # kernel.h's declarations of Embree's API (#include)
# the kernel's other units and headers (tracer/native/__init__.py's MORE_SOURCES, MORE_HEADERS)
MORE_SOURCES = ["tracer/native/trace.c", "tracer/native/camera.c", "tracer/native/shade.c"]
MORE_HEADERS = ["tracer/native/kernel.h", "tracer/native/trace.h"]
SCANNER = "tracer/native/scan.c"
# -ffp-contract=off: no fused multiply-adds, so the float64 tests round exactly as numpy's
CFLAGS = ["-O2", "-std=c11", "-fPIC", "-shared", "-ffp-contract=off", "-fno-math-errno"]
FIX = (
    "install one, then reinstall rayfarm (pip install . or pip install -e .): "
    "apt-get install gcc libc6-dev (Debian, Ubuntu), dnf install gcc (Fedora), "
    "apk add gcc musl-dev (Alpine); or set CC to a C compiler"
)


def compiler() -> list[str]:
    """The C compiler's command: $CC (may carry flags, e.g. "ccache gcc"), else cc, else gcc."""
    env = os.environ.get("CC", "").strip()
    if env:
        cmd = shlex.split(env)
        if shutil.which(cmd[0]) is None:
            raise CompileError(
                f"rayfarm's hits stage ({KERNEL}) is compiled at install, but the C compiler "
                f"CC={env!r} was not found; {FIX}"
            )
        return cmd
    for name in ("cc", "gcc"):
        if shutil.which(name):
            return [name]
    raise CompileError(
        f"rayfarm's hits stage ({KERNEL}) is compiled at install, but there is no C compiler "
        f"(cc or gcc) on PATH; {FIX}"
    )


class BuildKernel(build_ext):
    """build_ext for the one non-Python shared object: its own compiler command, its own name."""

    def get_ext_filename(self, fullname: str) -> str:
        return os.path.join(*fullname.split(".")) + ".so"  # _kernel.so, not _kernel.cpython-...

    def build_extension(self, ext: Extension) -> None:
        if not sys.platform.startswith("linux"):
            raise PlatformError(
                f"rayfarm's hits stage is built for Linux only (embreex's libembree4 .so), "
                f"not {sys.platform}"
            )
        source = Path(ext.sources[0])
        sources = [Path(p) for p in ext.sources]
        kernel = ext.name.endswith("_kernel")
        # the sources' SHA-256: the units, then the headers (tracer/native.source_digest())
        files = sources + [Path(p) for p in ext.depends] if kernel else [source]
        digest = hashlib.sha256(b"".join(p.read_bytes() for p in files)).hexdigest()
        symbol = "rf_kernel_sha256" if kernel else "rf_scan_sha256"
        stamp = Path(self.build_temp) / f"{symbol}.c"
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(f'const char {symbol}[] = "{digest}";\n')
        out = Path(self.get_ext_fullpath(ext.name))
        out.parent.mkdir(parents=True, exist_ok=True)
        cmd = [*compiler(), *CFLAGS, *map(str, sources), str(stamp), "-o", str(out), "-lm"]
        print(" ".join(cmd))
        try:
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        except OSError as exc:
            raise CompileError(f"{cmd[0]} could not run ({exc}); {FIX}") from exc
        if res.returncode != 0:
            headers = ".h: No such file or directory" in res.stderr
            hint = "\nthe C library's headers are missing: apt-get install libc6-dev (Debian, "
            hint += "Ubuntu), dnf install glibc-devel (Fedora), then reinstall rayfarm"
            raise CompileError(
                f"compiling {source} failed: {' '.join(cmd)}\n{res.stderr.strip()[-4000:]}"
                + (hint if headers else "")
            )


# A fresh build folder each time: setuptools never empties ./build, so a module deleted from the
# source tree would still be copied from ./build/lib into the next wheel.
BUILD_BASE = tempfile.mkdtemp(prefix="rayfarm-build-")
atexit.register(shutil.rmtree, BUILD_BASE, ignore_errors=True)

setup(
    ext_modules=[
        Extension(
            "tracer.native._kernel",
            sources=[KERNEL, *MORE_SOURCES],
            depends=[HEADER, *MORE_HEADERS],
        ),
        Extension("tracer.native._scan", sources=[SCANNER]),
    ],
    cmdclass={"build_ext": BuildKernel},
    options={"build": {"build_base": BUILD_BASE}},
)
