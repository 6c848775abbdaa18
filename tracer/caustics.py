"""Caustics (scene-v1's extension ``caustics``): forward tracing from the point lights.

The lecture's forward pass, only where a scene needs it: photons leave each point light toward the
specular objects only (kr > 0 or kt > 0), follow the Whitted rules through them (a kr child and a
kt child at every specular hit, Snell's law, total internal reflection along the reflected
direction, at most ``image.max_depth`` specular steps, children lighter than ``image.min_weight``
dropped as the eye rays' are, and paths whose Π k falls below ROULETTE = 0.25 carried on by
Russian roulette: with probability Π k / 0.25, then at weight 0.25, so unbiased), and are
stored where they land on a diffuse surface (kd > 0) after at least one specular step
(tracer/photon_map.py). A scene without a specular surface, a diffuse surface or a light traces
none; one whose specular objects no light reaches traces one generation (aimed at them, stopped
short) and stores none. Either way its map is empty and it renders exactly as without the block.

Aiming. For each light, every specular group (a sphere, a cone, a non-convex polygon; the
triangles of one material; any specular plane: the whole sphere) is bounded by a sphere, which the
light sees as a cone of directions of solid angle Ω_g (all 4π when the light is inside it). Group
g gets n_g ≥ 1 of the light's photons (∝ Ω_g), spread uniformly over its cone (a Fibonacci lattice
with a random shift from image.seed: stratified for any n_g). Cones overlap, so a direction ω is
drawn with density p(ω) = Σ_g n_g·[ω ∈ cone g] / (N_light·Ω_g) and its photon carries
dω = 1 / Σ_g n_g·[ω ∈ cone g] / Ω_g (the one-sample estimator of the union: unbiased whatever the
overlap). A light's photons are the scene's N shared ∝ Σ_g Ω_g × the light's mean colour.

Weights. The contract: a path's caustic light is colour × Π k × kd·C·cos θ × J, J the beam
compression relative to free space over the same path (J = 1 for flat mirrors and slabs). A
photon of a ray tube of solid angle dω landing where the tube's cross-section is G·dω (area ⟂ to
the ray) lands with density cos θ / (G·dω) per unit area; it carries

    power = colour × Π k × dω × G_flat

where G_flat is the cross-section the same path's tube would have if every surface it met were
flat (its tangent plane at the hit): ray differentials (Igehy 1999) carried along the path with
dN = 0. Then Σ power / (π r²) estimates colour × Π k × cos θ × G_flat / G, and J = G_flat / G:
1 for flat mirrors (G = G_flat = L², L the unfolded length: the mirror image of the light, no
fall-off) and for flat slabs (the shifted light), > 1 where a curved surface focuses.
"""

from __future__ import annotations

import time

import numpy as np

from .photon_map import Lookup, PhotonMap
from .spawn import spawn
from .surfaces import surfaces
from .vec import cross, dot, normalize, take

RADIUS_PER_EXTENT = 100  # default radius: 1/100 of the largest side of the bounding box
MAX_GROUPS = 64  # more analytic specular primitives than this: grouped by material instead
GOLDEN = 0.6180339887498949
BOUND_SLACK = 1e-6  # bounding spheres are grown by this (relative) against rounding
ROULETTE = 0.25  # paths whose Π k falls below this go on by Russian roulette


def radius(world) -> float:
    """The scene's density-estimate radius in normalised units (the document's is in scene
    units)."""
    c = world.scene.caustics
    if c is not None and c.radius is not None:
        return float(c.radius) / world.scale
    return 2.0 / RADIUS_PER_EXTENT  # the normalised bounding box's largest side is 2


def _sphere_of(points: np.ndarray) -> tuple[np.ndarray, float]:
    lo, hi = points.min(axis=0), points.max(axis=0)
    c = (lo + hi) / 2.0
    return c, float(np.sqrt(((points - c) ** 2).sum(axis=1)).max())


def specular_groups(world) -> tuple[np.ndarray, np.ndarray, bool]:
    """Bounding spheres (centres (G, 3), radii (G,)) of the scene's specular groups (module
    docstring), and whether a specular plane makes every direction count."""
    m, p = world.materials, world.prims
    spec = (m.kr > 0.0) | (m.kt > 0.0)
    plane = bool(spec[p.plane_mat].any()) if len(p.plane_mat) else False
    items = []  # (material, centre, radius)
    for i in np.flatnonzero(spec[p.sph_mat]) if len(p.sph_mat) else []:
        items.append((int(p.sph_mat[i]), p.sph_center[i], float(p.sph_radius[i])))
    for i in np.flatnonzero(spec[p.cone_mat]) if len(p.cone_mat) else []:
        top = p.cone_base[i] + p.cone_axis[i] * p.cone_height[i]
        r1 = p.cone_r0[i] + p.cone_slope[i] * p.cone_height[i]
        c = (p.cone_base[i] + top) / 2.0
        items.append((int(p.cone_mat[i]), c, float(p.cone_height[i] / 2.0 + max(p.cone_r0[i], r1))))
    for i in np.flatnonzero(spec[p.poly_mat]) if len(p.poly_mat) else []:
        c, r = _sphere_of(np.asarray(world.prims.poly_vertices[i], float))
        items.append((int(p.poly_mat[i]), c, r))
    if len(items) > MAX_GROUPS:  # one group per material: the union of its primitives' spheres
        by_mat: dict[int, list] = {}
        for mat, c, r in items:
            by_mat.setdefault(mat, []).append((c, r))
        items = []
        for mat, cs in by_mat.items():
            pts = np.concatenate([np.stack([c - r, c + r]) for c, r in cs])
            c, _ = _sphere_of(pts)
            items.append((mat, c, max(float(np.linalg.norm(ci - c)) + ri for ci, ri in cs)))
    centres = [c for _, c, _ in items]
    radii = [r for _, _, r in items]
    if len(p.tri_mat):
        for mat in np.unique(p.tri_mat[spec[p.tri_mat]]):
            c, r = _sphere_of(p.tri_corners[p.tri_mat == mat].reshape(-1, 3))
            centres.append(c)
            radii.append(r)
    c = np.array(centres, float).reshape(-1, 3)
    r = np.array(radii, float) * (1.0 + BOUND_SLACK) + BOUND_SLACK
    return c, r, plane


def _basis(a: np.ndarray):
    """Unit vectors u, v (k, 3) with a, u, v orthonormal."""
    helper = np.where((np.abs(a[:, 0]) < 0.9)[:, None], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    u = normalize(cross(a, helper))
    return u, cross(a, u)


def _emit(world, n_total: int, rng: np.random.Generator):
    """Origins, unit directions, colour × dω (k, 3) and the light of every photon shot."""
    centres, radii, plane = specular_groups(world)
    per_light = []
    for j in range(len(world.light_pos)):
        lp = world.light_pos[j]
        if plane:
            axes, cosa = np.array([[0.0, 0.0, 1.0]]), np.array([-1.0])
        else:
            v = centres - lp
            dist = np.sqrt(dot(v, v))
            inside = dist <= radii
            axes = np.where(inside[:, None], [0.0, 0.0, 1.0],
                            v / np.where(inside, 1.0, dist)[:, None])  # fmt: skip
            with np.errstate(invalid="ignore"):
                cosa = np.where(inside, -1.0, np.sqrt(np.maximum(0.0, 1.0 - (radii / dist) ** 2)))
        omega = 2.0 * np.pi * (1.0 - cosa)
        per_light.append((axes, cosa, omega))
    score = np.array([o.sum() * world.light_color[j].mean() for j, (_, _, o) in
                      enumerate(per_light)])  # fmt: skip
    if not len(score) or score.sum() <= 0.0:
        return None
    share = np.floor(n_total * score / score.sum()).astype(np.int64)
    out = []
    for j, (axes, cosa, omega) in enumerate(per_light):
        if share[j] <= 0 or score[j] <= 0.0:
            continue
        n_g = np.maximum(1, np.floor(share[j] * omega / omega.sum())).astype(np.int64)
        g = np.repeat(np.arange(len(omega)), n_g)
        i = np.arange(len(g)) - np.repeat(np.cumsum(n_g) - n_g, n_g)  # index within the group
        shift = rng.random((len(omega), 2))
        u1 = (i + shift[g, 0]) / n_g[g]
        u2 = (i * GOLDEN + shift[g, 1]) % 1.0
        cos_t = 1.0 - u1 * (1.0 - cosa[g])
        sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
        phi = 2.0 * np.pi * u2
        a = axes[g]
        bu, bv = _basis(a)
        d = normalize(a * cos_t[:, None] + bu * (sin_t * np.cos(phi))[:, None]
                      + bv * (sin_t * np.sin(phi))[:, None])  # fmt: skip
        # the density of the union (module docstring): every cone that holds d, its own always
        inv = np.zeros(len(g))
        for k in range(len(omega)):
            holds = (dot(d, np.broadcast_to(axes[k], d.shape)) >= cosa[k]) | (g == k)
            inv += np.where(holds, n_g[k] / omega[k], 0.0)
        dw = 1.0 / inv
        out.append((np.broadcast_to(world.light_pos[j], d.shape).copy(), d,
                    dw[:, None] * world.light_color[j], len(g)))  # fmt: skip
    if not out:
        return None
    o = np.concatenate([x[0] for x in out])
    d = np.concatenate([x[1] for x in out])
    w = np.concatenate([x[2] for x in out])
    return o, d, w, sum(x[3] for x in out)


def needed(world) -> bool:
    """Whether any photon could be stored: a light, a specular and a diffuse material in use,
    and max_depth ≥ 1."""
    m, p = world.materials, world.prims
    used = np.concatenate([p.plane_mat, p.tri_mat, p.sph_mat, p.cone_mat, p.poly_mat])
    used = used.astype(np.int64)
    if not len(world.light_pos) or not len(used) or world.max_depth < 1:
        return False  # (max_depth 0: no specular step, no photon)
    spec = ((m.kr > 0.0) | (m.kt > 0.0))[used]
    return bool(spec.any() and (m.kd[used] > 0.0).any())


def _refract_flat(d, n, eta, dd):
    """Snell's law for unit d (k, 3) against unit n facing it, relative index eta (k,), and the
    direction differentials dd (k, 2, 3) carried across a flat interface (dN = 0); under total
    internal reflection both follow the reflected direction."""
    cosi = -dot(n, d)
    k = 1.0 - eta * eta * (1.0 - cosi * cosi)
    tir = k < 0.0
    cost = np.sqrt(np.maximum(k, 0.0))
    t = eta[:, None] * d + (eta * cosi - cost)[:, None] * n
    refl = d + (2.0 * cosi)[:, None] * n
    t = np.where(tir[:, None], refl, t)
    dcos = -np.einsum("kjc,kc->kj", dd, n)  # d(cos i) per differential
    with np.errstate(divide="ignore", invalid="ignore"):  # cos t = 0: total reflection
        dmu = (eta - eta * eta * cosi / cost)[:, None] * dcos
        dt = eta[:, None, None] * dd + dmu[:, :, None] * n[:, None, :]
    dr = dd + (2.0 * dcos)[:, :, None] * n[:, None, :]
    return t, np.where(tir[:, None, None], dr, dt)


def build(world) -> PhotonMap:
    """The photon map of a World whose scene has ``caustics`` (module docstring)."""
    start = time.perf_counter()
    c = world.scene.caustics
    n_total = 100_000 if c is None else int(c.photons)
    r = radius(world)
    empty = np.zeros((0, 3))
    emitted = rays = 0
    found = []
    shot = _emit(world, n_total, np.random.default_rng([int(world.seed), 0xCA05])) if needed(
        world) else None  # fmt: skip
    if shot is not None:
        o, d, w, emitted = shot
        found, rays = _trace(world, o, d, w)
    parts = list(zip(*found, strict=True)) if found else [[empty], [empty], [empty]]
    f32 = [np.concatenate(part).astype(np.float32) for part in parts]
    return PhotonMap(
        f32[0], f32[1], f32[2],
        np.array(r), np.array(emitted, np.int64), np.array(rays, np.int64),
        np.array(time.perf_counter() - start),
    )  # fmt: skip


def _trace(world, o, d, w):
    """Follow the photons generation by generation; the stored ones (position, side normal,
    power) of each generation, and the rays traced."""
    rng = np.random.default_rng([int(world.seed), 0xCA05, 1])
    mats = world.materials
    min_weight = float(world.scene.image.min_weight)
    n = len(o)
    origin = np.full(n, -1, np.int64)
    outward = None
    k_path = np.ones(n)  # Π k (the adaptive-depth test's weight)
    u, v = _basis(d)
    dp = np.zeros((n, 2, 3))  # position differentials (flat reference)
    dd = np.stack([u, v], axis=1)  # direction differentials: the unit solid angle at the light
    found, rays = [], 0
    for depth in range(world.max_depth + 1):
        if not len(o):
            break
        rays += len(o)
        hits = world.hits.closest(o, d, origin, outward)
        rows = np.flatnonzero(hits.kind != 0)
        if not len(rows):
            break
        o, d, w, k_path = take(o, rows), take(d, rows), take(w, rows), k_path.take(rows)
        dp, dd = dp[rows], dd[rows]
        s = surfaces(world.prims, hits, rows, o, d)
        t = hits.t.take(rows)
        dp = dp + t[:, None, None] * dd  # free flight; the tube's ⟂ area is invariant to
        facing = np.where(dot(s.ng, d) > 0.0, -1.0, 1.0)  # sliding along d onto the surface
        nf = s.ng * facing[:, None]  # flat reference: the geometric (tangent-plane) normal
        if depth >= 1:
            lit = np.flatnonzero(mats.kd.take(s.mat) > 0.0)
            if len(lit):
                g = np.abs(dot(cross(dp[lit, 0], dp[lit, 1]), take(d, lit)))
                found.append((take(s.p, lit), take(nf, lit), take(w, lit) * g[:, None]))
        if depth == world.max_depth:
            break
        # project the position differentials onto the tangent plane (the next segment starts
        # there): dP += dt·D with dt = −(dP·N)/(D·N)
        dn = dot(d, nf)
        dp = dp - (np.einsum("kjc,kc->kj", dp, nf) / dn[:, None])[:, :, None] * d[:, None, :]
        kr, kt = mats.kr.take(s.mat), mats.kt.take(s.mat)
        refl, refr = np.flatnonzero(kr > 0.0), np.flatnonzero(kt > 0.0)
        if min_weight > 0.0:
            refl = refl[k_path[refl] * kr[refl] >= min_weight]
            refr = refr[k_path[refr] * kt[refr] >= min_weight]
        kid = np.concatenate([k_path.take(refl) * kr.take(refl),
                              k_path.take(refr) * kt.take(refr)])  # fmt: skip
        # Russian roulette: a child lighter than ROULETTE goes on with probability kid/ROULETTE,
        # then as heavy as ROULETTE (unbiased; drawn from image.seed)
        light = np.flatnonzero(kid < ROULETTE)
        boost = np.ones(len(kid))
        if len(light):
            live = rng.random(len(light)) * ROULETTE < kid[light]
            boost[light[live]] = ROULETTE / kid[light[live]]
            boost[light[~live]] = 0.0
        ns = s.ns * facing[:, None]  # the directions follow the shading normal, as the eye's
        nr = take(ns, refl)
        dr_ = take(d, refl)
        rd = dr_ - (2.0 * dot(nr, dr_))[:, None] * nr
        nfr = take(nf, refl)
        ddr = dd[refl] - (2.0 * np.einsum("kjc,kc->kj", dd[refl], nfr))[:, :, None] * nfr[:, None]
        entering = dot(take(s.ng, refr), take(d, refr)) < 0.0
        ior = mats.ior.take(s.mat.take(refr))
        eta = np.where(entering, 1.0 / ior, ior)
        td, _ = _refract_flat(take(d, refr), take(ns, refr), eta, dd[refr])
        _, ddt = _refract_flat(take(d, refr), take(nf, refr), eta, dd[refr])
        both = np.concatenate([refl, refr])
        new_d = normalize(np.concatenate([rd, td]))
        keep = np.flatnonzero(boost > 0.0)
        o, outward = spawn(take(s.p, both), take(s.ng, both), new_d, s.off.take(both))
        o, outward, d = take(o, keep), outward.take(keep), take(new_d, keep)
        k_path = kid.take(keep) * boost.take(keep)
        w = take(w, both.take(keep)) * (np.concatenate([kr.take(refl), kt.take(refr)])
                                        * boost).take(keep)[:, None]  # fmt: skip
        dp = np.concatenate([dp[refl], dp[refr]])[keep]
        dd = np.concatenate([ddr, ddt])[keep]
        origin = s.prim.take(both.take(keep))
    return found, rays


def caustic_light(world, s, rows: np.ndarray, d: np.ndarray, color: np.ndarray) -> np.ndarray:
    """kd·C·E (k, 3) at the hits `rows` of rays d, E the photon map's estimate (zero where
    kd = 0)."""
    look: Lookup = world.caustics_lookup
    out = np.zeros((len(rows), 3))
    kd = world.materials.kd[s.mat]
    lit = np.flatnonzero(kd > 0.0)
    if not len(lit):
        return out
    ng = s.ng[lit]
    n = ng * np.where(dot(ng, d[lit]) > 0.0, -1.0, 1.0)[:, None]  # the side the ray sees
    e = look.irradiance(s.p[lit], n)
    out[lit] = (kd[lit][:, None] * color[lit]) * e
    return out
