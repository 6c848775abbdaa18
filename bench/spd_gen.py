"""SPD-like scenes at sizes SPD's own files do not come in, for the loading benchmark (issue 13).

Eric Haines' SPD programs are C; these are their rules in numpy, written as NFF (6 significant
digits, as SPD prints) or as a scene-v1 JSON document with the same objects inline:

- ``tetra``: a tetrahedron subdivided ``size - 1`` times into 4 half-size ones, each leaf's 4
  faces as ``p 3`` (4**size triangles: size 8 is 65,536; size 6 is SPD's tetra_s6.nff, 4,096);
- ``mount``: a fractal mountain, a (2**size)^2 grid of heights from seeded midpoint displacement
  (not SPD's random numbers), two ``p 3`` per cell (2 * 4**size triangles: size 8 is 131,072),
  and SPD's four glass spheres on top;
- ``balls``: the sphereflake of bench/sphereflake.py (SPD's balls.c order) at ``size`` levels
  (size 5: 66,430 spheres) over SPD's floor square.

    python bench/spd_gen.py tetra 8 /tmp/tetra_s8.nff
    python bench/spd_gen.py mount 8 /tmp/mount_s8.json     # .json: a scene-v1 document
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

_HEADS = {
    "tetra": ("b 0.078 0.361 0.753\nv\nfrom 1.02285 -3.17715 -2.17451\nat -0.004103 -0.004103 "
              "0.216539\nup -0.816497 -0.816497 0.816497\nangle 45\nhither 1\nresolution 512 512\n"
              "l 2 -18 -5\n"),
    "mount": ("b 0.078 0.361 0.753\nv\nfrom -1.6 1.6 1.7\nat 0 0 0\nup 0 0 1\nangle 45\n"
              "hither 0.01\nresolution 512 512\nl -100 -100 100\n"),
    "balls": ("b 0.078 0.361 0.753\nv\nfrom 2.1 1.3 1.7\nat 0 0 0\nup 0 0 1\nangle 45\n"
              "hither 0.01\nresolution 512 512\nl 4 3 2\nl 1 -4 4\nl -3 1 5\n"),
}  # fmt: skip


def tetra(size: int) -> np.ndarray:
    """(4**size, 3, 3) triangles."""
    t = np.array([[[1.0, 1.0, 1.0], [-1.0, -1.0, 1.0], [1.0, -1.0, -1.0], [-1.0, 1.0, -1.0]]])
    for _ in range(size - 1):  # each tetrahedron -> the 4 at its corners, half the size
        mid = (t[:, :, None, :] + t[:, None, :, :]) / 2.0  # (k, 4, 4, 3): corner i, towards j
        t = mid.reshape(-1, 4, 3)
    faces = np.array([[0, 1, 2], [0, 3, 1], [0, 2, 3], [1, 3, 2]])
    return t[:, faces].reshape(-1, 3, 3)


def mount(size: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(2 * 4**size, 3, 3) triangles of a fractal height field and SPD's 4 spheres (4, 4)."""
    n = 2**size
    rng = np.random.default_rng(seed)
    h = np.zeros((n + 1, n + 1))
    step, amp = n, 0.5
    while step > 1:  # diamond-square midpoint displacement, coarse to fine
        half = step // 2
        h[half::step, half::step] = (
            h[:-1:step, :-1:step]
            + h[step::step, step::step]
            + h[:-1:step, step::step]
            + h[step::step, :-1:step]
        ) / 4
        h[half::step, half::step] += amp * rng.uniform(-1, 1, h[half::step, half::step].shape)
        h[::step, half::step] = (h[::step, :-1:step] + h[::step, step::step]) / 2
        h[half::step, ::step] = (h[:-1:step, ::step] + h[step::step, ::step]) / 2
        h[::step, half::step] += amp * rng.uniform(-1, 1, h[::step, half::step].shape)
        h[half::step, ::step] += amp * rng.uniform(-1, 1, h[half::step, ::step].shape)
        step, amp = half, amp / 2
    xs = np.linspace(-1.0, 1.0, n + 1)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    p = np.stack([gx, gy, h], axis=-1)
    a, b, c, d = p[:-1, :-1], p[1:, :-1], p[1:, 1:], p[:-1, 1:]
    tris = np.stack([np.stack([a, b, c], -2), np.stack([c, d, a], -2)], 2).reshape(-1, 3, 3)
    top = h.max()
    spheres = np.array([[-0.8, 0.8, top + 0.2, 0.17], [-0.661196, 0.661196, top - 0.08, 0.17],
                        [-0.749194, 0.98961, top - 0.08, 0.17], [-0.98961, 0.749194, top - 0.08,
                        0.17]])  # fmt: skip
    return tris, spheres


def _rows(fmt_prefix: str, values: np.ndarray) -> str:
    """One NFF entity per row of values, 6 significant digits."""
    cols = values.shape[1]
    line = fmt_prefix + " ".join(["%.6g"] * cols) + "\n"
    return "".join(line % tuple(r) for r in values.tolist())


def _polys_nff(tris: np.ndarray) -> str:
    line = "p 3\n%.6g %.6g %.6g\n%.6g %.6g %.6g\n%.6g %.6g %.6g\n"
    return "".join(line % tuple(r) for r in tris.reshape(-1, 9).tolist())


def nff(kind: str, size: int) -> str:
    out = [_HEADS[kind]]
    if kind == "tetra":
        out += ["f 1 0.2 0.2 1 0 100000 0 0\n", _polys_nff(tetra(size))]
    elif kind == "mount":
        tris, spheres = mount(size)
        out += ["f 1 1 1 0.1 0.1 101.148 0.9 1.5\n", _rows("s ", spheres),
                "f 0.5 0.45 0.35 1 0 100000 0 0\n", _polys_nff(tris)]  # fmt: skip
    else:
        sys.path.insert(0, str(Path(__file__).parent))
        from sphereflake import sphereflake

        spheres = sphereflake(size)
        out += [
            "f 1 0.75 0.33 0.8 0 100000 0 1\np 4\n12 12 -0.5\n-12 12 -0.5\n-12 -12 -0.5\n"
            "12 -12 -0.5\n",
            "f 1 0.9 0.7 0.5 0.5 3.0827 0 1\n",
            _rows("s ", spheres),
        ]
    return "".join(out)


def document(kind: str, size: int) -> dict:
    """The same scene as a scene-v1 document (through the NFF reader: one source of truth)."""
    sys.path.insert(0, str(Path(__file__).parent.parent))
    from tracer.loaders.nff import parse_nff

    doc = parse_nff(nff(kind, size))
    return json.loads(json.dumps(doc, default=lambda a: a.tolist()))


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 3 or args[0] not in _HEADS:
        print(__doc__, file=sys.stderr)
        return 2
    kind, size, out = args[0], int(args[1]), Path(args[2])
    if out.suffix == ".json":
        out.write_text(json.dumps(document(kind, size), separators=(",", ":")))
    else:
        out.write_text(nff(kind, size))
    print(f"{out}: {out.stat().st_size:,} bytes", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
