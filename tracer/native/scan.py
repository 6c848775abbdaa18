"""The NFF reader's tokenizer: scan.c, built at install into ``_scan.so`` beside this file.

:func:`scan` splits ASCII text into white-space separated tokens as ``str.split()`` does and
converts every token that is a plain decimal number to the float Python's ``float()`` gives
(scan.c says how). A missing or stale library is a RuntimeError naming the fix, as for the
kernel (tracer/native/__init__.py).
"""

from __future__ import annotations

import ctypes
import hashlib
import threading
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).with_name("scan.c")
LIBRARY = Path(__file__).with_name("_scan.so")
REBUILD = "reinstall rayfarm with a C compiler present (pip install -e . in a source tree, or make)"
NUMBER, DIGITS = 1, 2  # flags: a plain decimal number; digits only (an unsigned integer)

_lock = threading.Lock()
_lib: ctypes.CDLL | None = None


def _open() -> ctypes.CDLL:
    if not LIBRARY.exists():
        raise RuntimeError(f"the NFF tokenizer {LIBRARY} is not built: {REBUILD}")
    try:
        lib = ctypes.CDLL(str(LIBRARY))
    except OSError as exc:
        raise RuntimeError(f"the NFF tokenizer {LIBRARY} does not load ({exc}): {REBUILD}") from exc
    if SOURCE.exists():
        try:
            built = (ctypes.c_char * 65).in_dll(lib, "rf_scan_sha256").value.decode()
        except ValueError:
            built = "unknown"
        if built != hashlib.sha256(SOURCE.read_bytes()).hexdigest():
            raise RuntimeError(f"{LIBRARY} was built from another {SOURCE.name}: {REBUILD}")
    vp, i64 = ctypes.c_void_p, ctypes.c_int64
    lib.rf_scan_count.argtypes = [ctypes.c_char_p, i64]
    lib.rf_scan_count.restype = i64
    lib.rf_scan.argtypes = [ctypes.c_char_p, i64, vp, vp, vp, vp]
    lib.rf_scan.restype = i64
    return lib


def load() -> ctypes.CDLL:
    global _lib
    with _lock:
        if _lib is None:
            _lib = _open()
        return _lib


def scan(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(start, end, value, flags) of every token of ASCII ``data``: byte offsets (int64), the
    number's value (float64, NaN where the token is not a plain decimal number) and flags
    (uint8: NUMBER, DIGITS)."""
    lib = load()
    n = lib.rf_scan_count(data, len(data))
    start, end = np.empty(n, np.int64), np.empty(n, np.int64)
    value, flags = np.empty(n, np.float64), np.empty(n, np.uint8)
    got = lib.rf_scan(data, len(data), start.ctypes.data, end.ctypes.data, value.ctypes.data,
                      flags.ctypes.data)  # fmt: skip
    assert got == n, (got, n)
    return start, end, value, flags
