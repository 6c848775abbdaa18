"""The compiled hits stage (kernel.c): built with the machine's C compiler on first use, cached.

kernel.c links the libembree4 that the embreex wheel ships (the same library embreex uses; the
wheel has no headers, so kernel.c declares the part of Embree's C API it calls). It is compiled
once per source, library and flags into a cache directory (``$RAYFARM_NATIVE_CACHE``, else
``~/.cache/rayfarm/native``) by a write-then-rename, so processes racing to build it are safe.

``RAYFARM_KERNEL`` chooses the hits stage: ``auto`` (default: native where it builds, else the
numpy hull walk of tracer/intersect.py), ``native`` (an error where it cannot build) or ``numpy``.
Nothing here prints; why the native stage is unavailable is in ``unavailable_reason()``.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path

SOURCE = Path(__file__).with_name("kernel.c")
# -ffp-contract=off: no fused multiply-adds, so the float64 tests round exactly as numpy's
CFLAGS = ("-O2", "-std=c11", "-fPIC", "-shared", "-ffp-contract=off", "-fno-math-errno")

_lock = threading.Lock()
_lib: ctypes.CDLL | None = None
_reason: str | None = None
_tried = False


def embree_library() -> Path | None:
    """The libembree4 shared library inside the embreex wheel (None if there is none)."""
    import embreex

    libs = Path(embreex.__file__).resolve().parent.parent / "embreex.libs"
    found = sorted(libs.glob("libembree4*.so*")) if libs.is_dir() else []
    return found[0] if found else None


def cache_dir() -> Path:
    env = os.environ.get("RAYFARM_NATIVE_CACHE")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "rayfarm" / "native"


def mode() -> str:
    value = os.environ.get("RAYFARM_KERNEL", "auto").strip().lower() or "auto"
    if value not in ("auto", "native", "numpy"):
        raise ValueError(f"RAYFARM_KERNEL must be auto, native or numpy, not {value!r}")
    return value


def build(compiler: str | None = None) -> Path:
    """Compile kernel.c against embreex's libembree4 (if not cached); the shared object's path.
    The cache key is the source, the library and the flags, so a prebuilt cache (a container
    image's) serves a machine without a compiler. Raises RuntimeError naming what is missing or
    what the compiler said."""
    lib = embree_library()
    if lib is None:
        raise RuntimeError("embreex ships no libembree4 shared library here")
    source = SOURCE.read_bytes()
    key = hashlib.sha256(b"\0".join([source, str(lib).encode(), " ".join(CFLAGS).encode()]))
    out = cache_dir() / f"rayfarm-kernel-{key.hexdigest()[:16]}.so"
    if out.exists():
        return out
    cc = compiler or os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise RuntimeError("no C compiler (cc or gcc) on PATH")
    if shutil.which(cc) is None:
        raise RuntimeError(f"the C compiler {cc!r} was not found")
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    cmd = [cc, *CFLAGS, str(SOURCE), "-o", tmp, str(lib), f"-Wl,-rpath,{lib.parent}", "-lm"]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if res.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed: {res.stderr.strip()[-2000:]}")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def _declare(lib: ctypes.CDLL) -> ctypes.CDLL:
    vp, i64 = ctypes.c_void_p, ctypes.c_int64
    lib.rf_world_new.argtypes = [vp, ctypes.c_char_p]
    lib.rf_world_new.restype = vp
    lib.rf_world_error.argtypes = [vp]
    lib.rf_world_error.restype = ctypes.c_int
    lib.rf_world_free.argtypes = [vp]
    lib.rf_world_free.restype = None
    lib.rf_closest.argtypes = [vp, i64, vp, vp, vp, vp, vp, vp, vp, vp, vp]
    lib.rf_closest.restype = i64
    lib.rf_occluded.argtypes = [vp, i64, vp, vp, vp, vp, vp, vp]
    lib.rf_occluded.restype = i64
    lib.rf_local.argtypes = [vp, vp, i64, vp, vp, vp, vp, vp, vp, vp, vp, vp]
    lib.rf_local.restype = i64
    lib.rf_embree_version.argtypes = []
    lib.rf_embree_version.restype = i64
    version = lib.rf_embree_version()
    if not 40000 <= version < 50000:  # kernel.c declares Embree 4.x's ABI
        raise RuntimeError(f"libembree4 reports version {version}, not 4.x (kernel.c's ABI)")
    return lib


def load() -> ctypes.CDLL | None:
    """The kernel library, built if needed; None where RAYFARM_KERNEL=numpy or it cannot be
    built under auto (RuntimeError under native)."""
    global _lib, _reason, _tried
    m = mode()
    if m == "numpy":
        return None
    with _lock:  # the API builds Worlds in its threads: one build, and no one sees it half done
        if not _tried:
            try:
                _lib = _declare(ctypes.CDLL(str(build())))
            except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
                _lib, _reason = None, str(exc)
            _tried = True
    if _lib is None and m == "native":
        raise RuntimeError(
            f"RAYFARM_KERNEL=native, but the native kernel is unavailable: {_reason}"
        )
    return _lib


def describe() -> str:
    """Which hits stage Worlds get here: "native", or "numpy" with the reason (for logs)."""
    if load() is not None:
        return "native"
    return "numpy" if mode() == "numpy" else f"numpy (native kernel unavailable: {_reason})"


def unavailable_reason() -> str | None:
    """Why load() returned None (None when it did not, or was not asked)."""
    return _reason
