"""Image files through OpenImageIO: EXR keeps linear float32, PNG is 8-bit sRGB, clamped."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import OpenImageIO as oiio


def linear_to_srgb8(rgb: np.ndarray) -> np.ndarray:
    """Clamp to [0, 1], sRGB-encode, round to 8 bits."""
    x = np.clip(rgb.astype(np.float64), 0.0, 1.0)
    s = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)
    return np.round(s * 255.0).astype(np.uint8)


def write_image(path: str | Path, rgb: np.ndarray, metadata: dict | None = None) -> None:
    """Write (h, w, 3) linear float32 to .exr or .png, atomically (temp file, then rename).

    metadata: name → str/int/float, stored as image attributes (EXR keeps them all)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in (".exr", ".png"):
        raise ValueError(f"output must end in .exr or .png, not {path.name!r}")
    h, w, _ = rgb.shape
    if ext == ".exr":
        spec = oiio.ImageSpec(w, h, 3, oiio.FLOAT)
        spec.attribute("compression", "zip")
        pixels = np.ascontiguousarray(rgb, dtype=np.float32)
    else:
        spec = oiio.ImageSpec(w, h, 3, oiio.UINT8)
        spec.attribute("oiio:ColorSpace", "sRGB")
        pixels = linear_to_srgb8(rgb)
    for key, value in (metadata or {}).items():
        spec.attribute(key, value)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp{ext}")
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise OSError(f"cannot write {path}: {oiio.geterror()}")
    try:
        if not out.open(str(tmp), spec) or not out.write_image(pixels):
            raise OSError(f"cannot write {path}: {out.geterror()}")
    finally:
        out.close()
    os.replace(tmp, path)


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
