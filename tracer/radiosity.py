"""Radiosity (scene-v1's extension ``radiosity``): diffuse light bounced between surfaces.

The lecture's two-pass idea: a view-independent pass solves for the diffuse light on patches
(tracer/radiosity_patches.py), then the ray tracer gathers it at every diffuse hit
(tracer/radiosity_gather.py). With ρ = kd·C, a patch side's outgoing diffuse radiance is

    L_d = E + ρ·(D + H),   H = (1/π) ∫ L_in cos θ dω = Σ_j F(x → patch j) · L_d(j's side facing x)

where E is the material's emission, D the point lights' direct diffuse term (v1's max(0, N·L)
times the light's colour, where its shadow ray is free) and F the form factor from the point x to
the flat patch j (Lambert's contour formula, exact for a polygon seen whole), times the
visibility of one ray from x to a point of patch j drawn from image.seed. Patches are two-sided:
each side has its own H.

Shooting in generations (progressive refinement whose steps are bounces): generation 0 is every
patch's E + ρD, unshot; a bounce shoots every patch's unshot radiance at once to every patch it
sees (the matrix of form factors, built once, a block of shooters at a time, only for patches that
can shoot: ρ > 0 or E > 0, and toward patches that can use light: ρ > 0) and what a patch
receives, times ρ, is its unshot radiance for the next bounce. After n bounces a closed furnace
of emission E and reflectance ρ shows E·(1 + ρ + ... + ρ^n), → E / (1 − ρ).

The solution (`RadiositySolution`) is plain arrays; `solve(world)` computes it, deterministic
for a given document (every random draw comes from image.seed, every sum in a fixed order).
"""

from __future__ import annotations

import io
from dataclasses import dataclass, fields

import numpy as np

from .radiosity_patches import Patches, build_patches, on_surface
from .vec import dot

PATCHES_PER_EXTENT = 50  # default patch size: 1/50 of the largest side of the bounding box
SHOOTER_BLOCK = 64  # shooters whose form factors are computed together
TARGETS = 16  # points drawn on each shooter patch for the visibility rays
OFFSET = 2e-5  # visibility rays start this far (normalised units, × max(1, |x|)) off the surface
REACH = 1.0 - 1e-4  # and stop this short of the point they aim at (relative)
ROW_BLOCK = 256  # receivers gathered together in a bounce
# receivers × shooters at most (5 bytes each: 125 MB, a solve of about a minute): a finer patch
# size is coarsened to fit
MAX_PAIRS = 2.5e7


@dataclass
class RadiositySolution:
    """The solved diffuse light, in the World's normalised space: what the gather needs.

    Plain arrays (to_bytes / from_bytes: numpy's .npz, no pickle)."""

    centre: np.ndarray  # (N, 3) float64 patch centres (on their surfaces)
    normal: np.ndarray  # (N, 3) float64 unit geometric normals
    radius: np.ndarray  # (N,) float64 patch radii (centre to farthest vertex)
    area: np.ndarray  # (N,) float64
    owner: np.ndarray  # (N,) int64 primitive id, or -1 - i for plane i
    irradiance: np.ndarray  # (N, 2, 3) float64 H of the front (normal) side and the back
    radiance: np.ndarray  # (N, 2, 3) float64 L_d = E + ρ(D + H) of each side
    unshot: np.ndarray  # (N, 2, 3) float64 what the last bounce left to shoot (ρ × received)
    patch_size: np.ndarray  # () float64, normalised units
    bounces: np.ndarray  # () int64
    seconds: np.ndarray  # () float64 the solve's time (form factors, bounces)

    def __len__(self) -> int:
        return len(self.area)

    def to_bytes(self) -> bytes:
        buf = io.BytesIO()
        np.savez(buf, **{f.name: getattr(self, f.name) for f in fields(self)})
        return buf.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> RadiositySolution:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            return cls(**{f.name: z[f.name] for f in fields(cls)})

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def patch_size(world) -> float:
    """The scene's patch size in normalised units (the document's is in scene units)."""
    r = world.scene.radiosity
    if r is not None and r.patch_size is not None:
        return float(r.patch_size) / world.scale
    return 2.0 / PATCHES_PER_EXTENT  # the normalised bounding box's largest side is 2


def albedo(world, mat: np.ndarray, p_local: np.ndarray) -> np.ndarray:
    """ρ = kd·C at points (k, 3) of materials mat (C the colour or the checker's, as shading's
    surface_color)."""
    m = world.materials
    c = m.color[mat].copy()
    chk = m.checker[mat]
    if chk.any():
        pw = world.to_world(p_local[chk])
        cells = np.floor(pw / m.checker_size[mat[chk]][:, None]).sum(axis=1).astype(np.int64)
        odd = (cells & 1) == 1
        c[np.flatnonzero(chk)[odd]] = m.checker_color[mat[chk][odd]]
    return m.kd[mat][:, None] * c


def form_factors(x: np.ndarray, n: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """F (R, J) from points x (R, 3) with unit normals n (R, 3) to the flat polygons verts
    (J, 4, 3) seen whole: (1/2π) |Σ_edges β_k n·γ_k| (Lambert's contour integral; β_k the angle
    an edge subtends at x, γ_k the unit normal of the plane through x and the edge). A repeated
    vertex (a triangle) adds nothing. Component by component on (R, J) arrays."""
    unit = []
    for k in range(4):
        c = [verts[None, :, k, i] - x[:, i, None] for i in range(3)]
        inv = 1.0 / np.sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2])
        unit.append([ci * inv for ci in c])
    total = np.zeros((len(x), len(verts)))
    nx, ny, nz = (n[:, i, None] for i in range(3))
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(4):
            (ax, ay, az), (bx, by, bz) = unit[k], unit[(k + 1) % 4]
            cx, cy, cz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
            sin = np.sqrt(cx * cx + cy * cy + cz * cz)
            beta = np.arctan2(sin, ax * bx + ay * by + az * bz)
            term = (beta / sin) * (cx * nx + cy * ny + cz * nz)
            total += np.where(sin > 0.0, term, 0.0)
    return np.abs(total) * (1.0 / (2.0 * np.pi))


def _sides(x, n, c, m):
    """(receiver side, shooter side) of every pair (R, J): 0 = the normal's side, 1 the back;
    and which pairs face each other at all (neither lies in the other's plane)."""
    d = c[None, :, :] - x[:, None, :]
    dist = np.sqrt(np.einsum("rjc,rjc->rj", d, d))
    with np.errstate(divide="ignore", invalid="ignore"):
        hr = np.einsum("rjc,rc->rj", d, n) / dist
        hs = -np.einsum("rjc,jc->rj", d, m) / dist
    facing = (np.abs(hr) > 1e-9) & (np.abs(hs) > 1e-9) & (dist > 0.0)
    return (hr < 0.0).astype(np.uint8), (hs < 0.0).astype(np.uint8), facing


def _targets(world, p: Patches, shoot: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """TARGETS points (J, TARGETS, 3) on each shooter patch (drawn from rng, put back on the
    true surface): visibility rays aim at one of them, chosen by the pair."""
    uv = rng.random((len(shoot), TARGETS, 2))
    q = p.verts[shoot][:, None]  # (J, 1, 4, 3)
    u, v = uv[..., 0:1], uv[..., 1:2]
    t = (1 - u) * (1 - v) * q[:, :, 0] + u * (1 - v) * q[:, :, 1] + u * v * q[:, :, 2]
    t = t + (1 - u) * v * q[:, :, 3]
    rows = np.repeat(shoot, TARGETS)
    return on_surface(world.prims, p, rows, t.reshape(-1, 3)).reshape(len(shoot), TARGETS, 3)


def _visible(world, p: Patches, origins: np.ndarray, targets: np.ndarray, ri: np.ndarray,
             ji: np.ndarray, rs: np.ndarray, recv: np.ndarray) -> np.ndarray:  # fmt: skip
    """One occlusion ray per pair: from receiver ri's origin on side rs (origins (R, 2, 3)) to
    one of shooter ji's targets (J, TARGETS, 3). True where free."""
    pick = (ri * 7919 + ji * 104729) % TARGETS  # a fixed choice per pair
    o = origins[ri, rs]
    d = targets[ji, pick] - o
    dist = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
    d /= dist[:, None]
    blocked = world.hits.occluded(o, d, dist * REACH, p.prim[recv[ri]], rs == 0)
    return ~blocked


def _direct(world, p: Patches, rows: np.ndarray) -> np.ndarray:
    """D (k, 2, 3): the point lights' direct diffuse term max(0, N·L)·colour on each side."""
    out = np.zeros((len(rows), 2, 3))
    if not len(rows) or not len(world.light_pos):
        return out
    x, n = p.centre[rows], p.normal[rows]
    for j in range(len(world.light_pos)):
        to = world.light_pos[j] - x
        dist = np.sqrt(dot(to, to))
        lv = to / dist[:, None]
        ndl = dot(n, lv)
        side = (ndl < 0.0).astype(np.int64)
        lit = np.flatnonzero(np.abs(ndl) > 0.0)
        nrm = n[lit] * np.where(side[lit] == 0, 1.0, -1.0)[:, None]
        xo = x[lit] + (OFFSET * np.maximum(1.0, np.abs(x[lit]).max(axis=1)))[:, None] * nrm
        reach = world.light_pos[j] - xo
        rd = np.sqrt(dot(reach, reach))
        blocked = world.hits.occluded(xo, reach / rd[:, None], rd * (1.0 - 1e-9),
                                      p.prim[rows[lit]], side[lit] == 0)  # fmt: skip
        free = lit[~blocked]
        out[free, side[free]] += np.abs(ndl[free])[:, None] * world.light_color[j]
    return out


def _owner(world, p: Patches) -> np.ndarray:
    """Each patch's primitive id, planes as -1 - their index (what the gather matches hits by)."""
    owner = p.prim.copy()
    planes = np.flatnonzero(owner < 0)
    if len(planes):  # plane patches come in plane order: find each one's plane by its normal
        pn, pp = world.prims.plane_normal, world.prims.plane_point
        dist = np.abs(np.einsum("kpc,pc->kp", p.centre[planes][:, None] - pp[None], pn))
        agree = np.abs(p.normal[planes] @ pn.T) > 1.0 - 1e-12
        owner[planes] = -1 - np.argmin(np.where(agree, dist, np.inf), axis=1)
    return owner


def solve(world) -> RadiositySolution:
    """The radiosity solution of a World whose scene has ``radiosity`` (module docstring)."""
    import time

    start = time.perf_counter()
    r = world.scene.radiosity
    bounces = 8 if r is None else int(r.bounces)
    s = patch_size(world)
    last = np.inf
    while True:  # pairs fall as s^-4: coarsen until the matrix fits (module docstring)
        p = build_patches(world.prims, s)
        emission = world.materials.emission[p.mat]  # (N, 3)
        rho = albedo(world, p.mat, p.centre)  # (N, 3)
        recv = np.flatnonzero(rho.max(axis=1) > 0.0)
        shoot = np.flatnonzero((rho.max(axis=1) > 0.0) | (emission.max(axis=1) > 0.0))
        pairs = len(recv) * len(shoot)
        if pairs <= MAX_PAIRS:
            break
        if pairs > 0.99 * last:  # triangles smaller than any patch: one patch each, always
            raise ValueError(
                f"radiosity: {len(p)} patches even at patch size {s * world.scale:.3g} (every "
                f"triangle is at least one patch): {pairs:.3g} pairs exceed {MAX_PAIRS:.3g}; "
                "meshes of that many triangles cannot take part in radiosity yet")  # fmt: skip
        last = pairs
        s *= 1.02 * (pairs / MAX_PAIRS) ** 0.25
    n = len(p)
    radiance = np.zeros((n, 2, 3))
    radiance += emission[:, None, :]
    direct = _direct(world, p, np.arange(n))
    radiance += rho[:, None, :] * direct
    irradiance = np.zeros((n, 2, 3))
    unshot = radiance.copy()
    if bounces > 0 and len(recv) and len(shoot):
        ff, code = _matrix(world, p, recv, shoot)
        for _ in range(bounces):
            got = _shoot(ff, code, unshot[shoot])
            irradiance[recv] += got
            unshot = np.zeros((n, 2, 3))
            unshot[recv] = rho[recv][:, None, :] * got
            radiance[recv] += unshot[recv]
    return RadiositySolution(
        p.centre, p.normal, p.radius, p.area, _owner(world, p), irradiance, radiance, unshot,
        np.array(s), np.array(bounces), np.array(time.perf_counter() - start),
    )  # fmt: skip


def _matrix(world, p: Patches, recv: np.ndarray, shoot: np.ndarray):
    """Form factors (R, J) float32 × visibility, and each pair's sides (2·receiver + shooter
    side, uint8), receivers recv by shooters shoot, a block of shooters at a time."""
    rng = np.random.default_rng([int(world.seed), 0x7AD1])
    x, nr = p.flat[recv], p.face[recv]
    c = p.centre[recv]
    off = (OFFSET * np.maximum(1.0, np.abs(c).max(axis=1)))[:, None] * p.normal[recv]
    origins = np.stack([c + off, c - off], axis=1)  # (R, 2 sides, 3)
    ff = np.zeros((len(recv), len(shoot)), np.float32)
    code = np.zeros((len(recv), len(shoot)), np.uint8)
    for a in range(0, len(shoot), SHOOTER_BLOCK):
        js = shoot[a : a + SHOOTER_BLOCK]
        targets = _targets(world, p, js, rng)
        rs, ss, facing = _sides(x, nr, p.flat[js], p.face[js])
        facing &= recv[:, None] != js[None, :]
        f = np.where(facing, form_factors(x, nr, p.verts[js]), 0.0)
        ri, jj = np.nonzero(f > 0.0)
        if len(ri):
            vis = _visible(world, p, origins, targets, ri, jj, rs[ri, jj], recv)
            f[ri[~vis], jj[~vis]] = 0.0
        ff[:, a : a + len(js)] = f
        code[:, a : a + len(js)] = 2 * rs + ss
    return ff, code


def _shoot(ff: np.ndarray, code: np.ndarray, unshot: np.ndarray) -> np.ndarray:
    """What every receiver gets (R, 2, 3) when every shooter shoots its unshot (J, 2, 3): each
    pair carries from the shooter's side facing the receiver to the receiver's side facing it.
    Sums in a fixed order (einsum's own loops, not BLAS): the same bits on every run."""
    got = np.zeros((len(ff), 2, 3))
    unshot_t = np.ascontiguousarray(unshot.transpose(1, 2, 0))  # (2, 3, J)
    for a in range(0, len(ff), ROW_BLOCK):
        f, c = ff[a : a + ROW_BLOCK].astype(np.float64), code[a : a + ROW_BLOCK]
        for rs in (0, 1):
            for ss in (0, 1):
                m = np.where(c == 2 * rs + ss, f, 0.0)
                got[a : a + ROW_BLOCK, rs] += np.einsum("rj,cj->rc", m, unshot_t[ss])
    return got
