"""The compiled hits stage: kernel.c (with trace.c, camera.c and shade.c: the depth loop, camera
rays, fused shading), built at install into ``_kernel.so`` beside this file.

`pip install .` or `pip install -e .` compiles it (setup.py: the flags, the compiler, the error
that names the fix where there is none). The shared object is linked without libembree4: load()
first loads the libembree4 that the embreex wheel ships (the library embreex itself uses; the
wheel has no headers, so embree4.h declares the part of Embree 4's C API it calls) with
RTLD_GLOBAL, which resolves the kernel's rtc* symbols, then the kernel. There is no other hits
stage: a missing or unloadable kernel is a RuntimeError naming the fix.
"""

from __future__ import annotations

import ctypes
import hashlib
import threading
from pathlib import Path

SOURCE = Path(__file__).with_name("kernel.c")
HEADER = Path(__file__).with_name("embree4.h")  # kernel.h's #include
# the kernel's other units and headers, in setup.py's order (its sources, then its depends)
MORE_SOURCES = tuple(Path(__file__).with_name(n) for n in ("trace.c", "camera.c", "shade.c"))
MORE_HEADERS = tuple(Path(__file__).with_name(n) for n in ("kernel.h", "trace.h"))
LIBRARY = Path(__file__).with_name("_kernel.so")
REBUILD = "reinstall rayfarm with a C compiler present (pip install -e . in a source tree, or make)"

_lock = threading.Lock()
_lib: ctypes.CDLL | None = None


def embree_library() -> Path:
    """The libembree4 shared library inside the embreex wheel."""
    import embreex

    libs = Path(embreex.__file__).resolve().parent.parent / "embreex.libs"
    found = sorted(libs.glob("libembree4*.so*")) if libs.is_dir() else []
    if not found:
        raise RuntimeError(f"the embreex wheel ships no libembree4 shared library (in {libs})")
    return found[0]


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
    lib.rf_local.argtypes = [vp, vp, i64, vp, vp, vp, vp, vp, vp, vp, vp, vp, vp]
    lib.rf_local.restype = i64
    lib.rf_trace.argtypes = [vp, vp, vp, i64, vp, vp, ctypes.c_double, vp, vp]
    lib.rf_trace.restype = i64
    lib.rf_trace_camera.argtypes = [vp, vp, vp, vp, i64, i64, vp, vp, vp, vp, ctypes.c_double,
                                    vp, vp]  # fmt: skip
    lib.rf_trace_camera.restype = i64
    u32 = ctypes.c_uint32
    lib.rf_pixel_offsets.argtypes = [u32, i64, i64, i64, i64, vp, vp, vp, vp]
    lib.rf_pixel_offsets.restype = None
    lib.rf_progressive_offsets.argtypes = [u32, i64, i64, i64, vp, vp, vp, vp]
    lib.rf_progressive_offsets.restype = None
    lib.rf_embree_version.argtypes = []
    lib.rf_embree_version.restype = i64
    version = lib.rf_embree_version()
    if not 40000 <= version < 50000:  # kernel.c declares Embree 4.x's ABI
        raise RuntimeError(f"libembree4 reports version {version}, not 4.x (kernel.c's ABI)")
    return lib


def kernel_files() -> tuple[Path, ...]:
    """The kernel's sources then its headers, in the order setup.py compiles and hashes them."""
    return (SOURCE, *MORE_SOURCES, HEADER, *MORE_HEADERS)


def source_digest() -> str:
    """SHA-256 of the kernel's files, kernel_files() in order (setup.py records the same)."""
    return hashlib.sha256(b"".join(p.read_bytes() for p in kernel_files())).hexdigest()


def _check_fresh(lib: ctypes.CDLL) -> None:
    """Where kernel.c sits beside the library (a source tree, or the copy a wheel ships), the
    library must have been built from it."""
    if not all(p.exists() for p in kernel_files()):
        return
    try:
        built = (ctypes.c_char * 65).in_dll(lib, "rf_kernel_sha256").value.decode()
    except ValueError:  # a library from before the build recorded its source
        built = "unknown"
    if built != source_digest():
        raise RuntimeError(f"{LIBRARY} was built from another {SOURCE.name}: {REBUILD}")


def _open() -> ctypes.CDLL:
    if not LIBRARY.exists():
        raise RuntimeError(f"the native kernel {LIBRARY} is not built: {REBUILD}")
    try:
        ctypes.CDLL(str(embree_library()), mode=ctypes.RTLD_GLOBAL)  # the kernel's rtc* symbols
        lib = ctypes.CDLL(str(LIBRARY))
    except OSError as exc:
        raise RuntimeError(f"the native kernel {LIBRARY} does not load ({exc}): {REBUILD}") from exc
    _check_fresh(lib)
    return _declare(lib)


def load() -> ctypes.CDLL:
    """The kernel library with its functions declared; RuntimeError (naming the fix) where it
    is missing, stale or does not load. Thread-safe: the API builds Worlds in its threads."""
    global _lib
    with _lock:
        if _lib is None:
            _lib = _open()
        return _lib


def describe() -> str:
    """One line for logs: the kernel's file and the Embree it runs on."""
    v = load().rf_embree_version()
    return f"native kernel {LIBRARY.name}, Embree {v // 10000}.{v // 100 % 100}.{v % 100}"
