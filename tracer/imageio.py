"""Image files through OpenImageIO: EXR keeps linear float32, PNG is 8-bit sRGB, clamped."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import OpenImageIO as oiio


def _srgb8_exact(x: np.ndarray) -> np.ndarray:
    """The definition: clamp to [0, 1], sRGB-encode in float64, round to 8 bits (float)."""
    x = np.clip(np.asarray(x, np.float64), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(s * 255.0)


def _srgb8_tables() -> tuple[np.ndarray, np.ndarray]:
    """The definition is a step function of x: 255 thresholds (the least float64 with each
    code k = 1..255, by bisection on the bit patterns, 64 steps) say it all. For float32 input:
    thr32[k] = the least float32 >= threshold k (thr32[0] = -1, thr32[256] = inf), and a code
    per bucket of 4,096 float32 patterns (its first value's code); a bucket holds at most one
    threshold (they are >= 3e-4 apart in x, a bucket at most 2.4e-4 wide)."""
    k = np.arange(1, 256)
    lo = np.zeros(255, np.int64)
    hi = np.full(255, np.float64(1.0).view(np.int64))
    for _ in range(64):
        mid = (lo + hi) // 2
        ge = _srgb8_exact(mid.view(np.float64)) >= k
        hi, lo = np.where(ge, mid, hi), np.where(ge, lo, mid)
    t64 = hi.view(np.float64)
    t32 = t64.astype(np.float32)
    t32 = np.where(t32.astype(np.float64) < t64, np.nextafter(t32, np.float32(2)), t32)
    thr32 = np.concatenate([[-1.0], t32, [np.inf]]).astype(np.float32)
    first = (np.arange((0x3F800000 >> 12) + 1, dtype=np.uint32) << 12).view(np.float32)
    bucket = np.searchsorted(t32, first, side="right").astype(np.uint8)
    return thr32, bucket


_SRGB8: tuple[np.ndarray, np.ndarray] | None = None


def linear_to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """Clamp to [0, 1], sRGB-encode, round to 8 bits; NaN gives 0.

    float32 input (every image here) goes through exact tables instead of np.power: 1280x1024
    in ~30 ms instead of ~260 ms, the same codes (tests/tracer/test_images.py checks them)."""
    global _SRGB8
    rgb = np.asarray(rgb)
    if rgb.dtype != np.float32:
        return np.nan_to_num(_srgb8_exact(rgb), nan=0.0).astype(np.uint8)
    if _SRGB8 is None:
        _SRGB8 = _srgb8_tables()
    thr32, bucket = _SRGB8
    x = np.clip(np.nan_to_num(rgb, nan=0.0), 0.0, 1.0)
    code = bucket[(x.view(np.uint32) & 0x7FFFFFFF) >> 12]  # (the mask: -0.0)
    code += x >= thr32[code.astype(np.intp) + 1]
    return code


CONVERT_ROWS = 64  # PNG rows converted to 8-bit sRGB at once (ImageWriter.write_rows)


class ImageWriter:
    """An .exr or .png written band of rows by band of rows, atomically (a temp file, renamed
    into place when the writer closes after every row was written; removed on any error).

    ``with ImageWriter(path, width, height, metadata) as out: out.write_rows(y0, band)`` with
    bands of linear float32 (rows, width, 3) in any order: only one band is ever in memory.
    metadata: name → str/int/float, stored as image attributes (EXR keeps them all)."""

    def __init__(self, path: str | Path, width: int, height: int, metadata: dict | None = None):
        self.path = Path(path)
        self.ext = self.path.suffix.lower()
        if self.ext not in (".exr", ".png"):
            raise ValueError(f"output must end in .exr or .png, not {self.path.name!r}")
        if self.ext == ".exr":
            spec = oiio.ImageSpec(width, height, 3, oiio.FLOAT)
            spec.attribute("compression", "zip")
        else:
            spec = oiio.ImageSpec(width, height, 3, oiio.UINT8)
            spec.attribute("oiio:ColorSpace", "sRGB")
        for key, value in (metadata or {}).items():
            spec.attribute(key, value)
        self.width, self.height, self.spec = width, height, spec
        self.tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp{self.ext}")
        self.rows = 0
        self._out = None

    def __enter__(self) -> ImageWriter:
        out = oiio.ImageOutput.create(str(self.tmp))
        if out is None:
            raise OSError(f"cannot write {self.path}: {oiio.geterror()}")
        if not out.open(str(self.tmp), self.spec):
            raise OSError(f"cannot write {self.path}: {out.geterror()}")
        self._out = out
        return self

    def write_rows(self, y0: int, rgb: np.ndarray) -> None:
        """Rows y0 .. y0 + len(rgb) of the image: (rows, width, 3) linear float. A PNG's rows
        are converted to sRGB CONVERT_ROWS at a time, which bounds the conversion's temporaries."""
        step = len(rgb) if self.ext == ".exr" else CONVERT_ROWS
        for a in range(0, len(rgb), step):
            part = rgb[a : a + step]
            if self.ext == ".exr":
                pixels = np.ascontiguousarray(part, dtype=np.float32)
            else:
                pixels = linear_to_srgb8(part)
            if not self._out.write_scanlines(y0 + a, y0 + a + len(part), 0, pixels):
                raise OSError(f"cannot write {self.path}: {self._out.geterror()}")
        self.rows += len(rgb)

    def __exit__(self, exc_type, exc, tb) -> None:
        self._out.close()
        if exc_type is not None:  # the error goes on; the half-written file does not stay
            self.tmp.unlink(missing_ok=True)
            return
        if self.rows != self.height:
            self.tmp.unlink(missing_ok=True)
            raise ValueError(f"{self.path}: {self.rows} of {self.height} rows were written")
        os.replace(self.tmp, self.path)


def write_image(path: str | Path, rgb: np.ndarray, metadata: dict | None = None) -> None:
    """Write (h, w, 3) linear float32 to .exr or .png, atomically (ImageWriter, one band)."""
    h, w, _ = rgb.shape
    with ImageWriter(path, w, h, metadata) as out:
        out.write_rows(0, rgb)


def read_image(path: str | Path) -> tuple[np.ndarray, dict]:
    """(pixels (h, w, c) float32 for EXR, uint8 for PNG, {attribute: value})."""
    inp = oiio.ImageInput.open(str(path))
    if inp is None:
        raise OSError(f"cannot read {path}: {oiio.geterror()}")
    try:
        spec = inp.spec()
        fmt = oiio.FLOAT if spec.format == oiio.FLOAT else oiio.UINT8
        pixels = inp.read_image(0, 0, 0, spec.nchannels, fmt)
        attrs = {a.name: a.value for a in spec.extra_attribs}
    finally:
        inp.close()
    return np.asarray(pixels), attrs
