"""A slow, obviously-correct float64 reference tracer for scene-v1 (the test oracle).

Written straight from the scene-v1 contract (docs/scene-format.md) and the lecture's pseudo-code,
one Python-level ray at a time. It deliberately imports nothing from the ``tracer`` package: tests
compare the fast tracer against it on tiny images.

Conventions (where the spec leaves room):

* A hit counts for t > 0 (every ray: primary, secondary and shadow).
* Secondary and shadow rays start at P + OFFSET_REL * M * sign(Ng . d) * Ng, i.e. pushed off the
  surface along the geometric normal, toward the side the new ray travels, where M is the hit's
  own magnitude: max|P| + max|o| + t + the primitive's magnitude (the largest |coordinate| of its
  bounds; a plane's point), everything float64's rounding of the hit point is relative to. The
  offset follows the hit, not the scene: a 0.3-wide object beside a sphere of radius 1e7 is
  spawned from as precisely as it would be alone (OFFSET_REL = 1e-12 is ~1e4 float64 roundings;
  Scene.offset_of can be replaced to give another rule).
* "Outward" geometric normals, used to decide entering vs leaving for refraction: sphere and cone
  point away from the axis/centre; a plane uses its ``normal``; a polygon uses its Newell normal
  (right-hand rule: vertices counter-clockwise seen from outside); a triangle uses
  (v1 - v0) x (v2 - v0). The ray enters when Ng . D < 0 (relative index 1/ior), else leaves (ior).
* Reflection and refraction directions use the shading normal N, turned to face against D.
* Crossing test: sign(v) is -1 for v < 0 and +1 otherwise (a vertex on the test axis counts as
  lying above it), so each edge that truly crosses the +u axis is counted exactly once.
* Triangles are closed (points on edges hit): all three barycentric weights >= 0. Per-vertex
  normals are made unit length, interpolated, and the result is normalised.
* ``background`` and ``ambient`` have no default in the spec, so they are required here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

OFFSET_REL = 1e-12

MATERIAL_DEFAULTS = {
    "color": [1.0, 1.0, 1.0],
    "ka": 0.1,
    "kd": 0.9,
    "ks": 0.0,
    "shininess": 32.0,
    "kr": 0.0,
    "kt": 0.0,
    "ior": 1.0,
    "checker": None,
}


# --- small vector helpers ---------------------------------------------------------------------


def vec(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64).reshape(3)


def dot(a, b) -> float:
    return float(a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def cross(a, b) -> np.ndarray:
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def normalize(a) -> np.ndarray:
    return a / math.sqrt(dot(a, a))


def solve_quadratic(a: float, b: float, c: float) -> list[float]:
    """Real roots of a t^2 + b t + c = 0, ascending (numerically stable form)."""
    if a == 0.0:
        return [] if b == 0.0 else [-c / b]
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return []
    q = -0.5 * (b + math.copysign(math.sqrt(disc), b))
    if q == 0.0:  # b == 0 and c == 0: double root at 0
        return [0.0, 0.0]
    return sorted([q / a, c / q])


# --- reflection / refraction ----------------------------------------------------------------


def reflect(d, n) -> np.ndarray:
    """Mirror direction D - 2 (N.D) N."""
    return d - 2.0 * dot(n, d) * n


def refract(d, n, eta: float) -> np.ndarray | None:
    """Snell's law. d unit, n unit facing against d, eta = n_from / n_to; None on TIR."""
    cos_i = -dot(n, d)
    k = 1.0 - eta * eta * (1.0 - cos_i * cos_i)
    if k < 0.0:
        return None
    return normalize(eta * d + (eta * cos_i - math.sqrt(k)) * n)


def transmit(d, n, eta: float) -> np.ndarray:
    """Direction the kt term follows: refracted, or reflected under total internal reflection."""
    t = refract(d, n, eta)
    return reflect(d, n) if t is None else t


def relative_eta(d, ng_outward, ior: float) -> float:
    """1/ior when the ray enters (outward geometric normal against D), ior when it leaves."""
    return 1.0 / ior if dot(ng_outward, d) < 0.0 else ior


# --- the crossing test (lecture pseudo-code) ------------------------------------------------


def _sign(x: float) -> int:
    return -1 if x < 0.0 else 1


def inside_polygon_2d(u: float, v: float, verts) -> bool:
    """Is (u, v) inside the 2-D polygon ``verts``? Crossings of the +u' axis, counted as in the
    lecture after translating (u, v) to the origin."""
    pts = [(float(a) - u, float(b) - v) for a, b in verts]
    p = len(pts)
    num_crossings = 0
    sign_holder = _sign(pts[0][1])
    for a in range(p):
        b = (a + 1) % p
        ua, va = pts[a]
        ub, vb = pts[b]
        next_sign_holder = _sign(vb)
        if sign_holder != next_sign_holder:
            if ua > 0 and ub > 0:
                num_crossings += 1
            elif ua > 0 or ub > 0:
                intercept = ua - va * (ub - ua) / (vb - va)
                if intercept > 0:
                    num_crossings += 1
        sign_holder = next_sign_holder
    return num_crossings % 2 == 1


def dominant_axis_projection(normal, points) -> list[tuple[float, float]]:
    """Drop the coordinate in which the normal has its largest magnitude."""
    k = int(np.argmax(np.abs(normal)))
    keep = [i for i in range(3) if i != k]
    return [(float(p[keep[0]]), float(p[keep[1]])) for p in points]


# --- primitives -----------------------------------------------------------------------------


@dataclass
class Hit:
    t: float
    point: np.ndarray
    geo_normal: np.ndarray  # unit, outward (see module docstring)
    shading_normal: np.ndarray  # unit, not yet turned toward the ray
    material: dict
    obj: object = None  # the primitive hit (Scene.intersect fills it in)
    mag: float = 0.0  # the hit's magnitude M (module docstring; Scene.intersect)


def ray_plane_t(o, d, n, point) -> float | None:
    """t = -(N.Ro + D) / (N.Rd) with D = -N.point; None when the ray is parallel."""
    nd = dot(n, d)
    if nd == 0.0:
        return None
    return -(dot(n, o) - dot(n, point)) / nd


class Sphere:
    def __init__(self, obj, mat):
        self.c, self.r, self.mat = vec(obj["center"]), float(obj["radius"]), mat
        self.bounds = [self.c - self.r, self.c + self.r]

    def intersect(self, o, d, tmin):
        oc = o - self.c
        roots = solve_quadratic(dot(d, d), 2.0 * dot(d, oc), dot(oc, oc) - self.r * self.r)
        for t in roots:
            if t > tmin:
                p = o + t * d
                n = (p - self.c) / self.r
                return Hit(t, p, n, n, self.mat)
        return None


class Plane:
    def __init__(self, obj, mat):
        self.p, self.n, self.mat = vec(obj["point"]), normalize(vec(obj["normal"])), mat
        self.bounds = []

    def intersect(self, o, d, tmin):
        t = ray_plane_t(o, d, self.n, self.p)
        if t is None or t <= tmin:
            return None
        return Hit(t, o + t * d, self.n, self.n, self.mat)


def newell_normal(verts) -> np.ndarray:
    n = np.zeros(3)
    for i in range(len(verts)):
        n += cross(verts[i], verts[(i + 1) % len(verts)])
    return normalize(n)


class Polygon:
    def __init__(self, obj, mat):
        self.v = [vec(p) for p in obj["vertices"]]
        self.n, self.mat = newell_normal(self.v), mat
        self.uv = dominant_axis_projection(self.n, self.v)
        self.bounds = self.v

    def intersect(self, o, d, tmin):
        t = ray_plane_t(o, d, self.n, self.v[0])
        if t is None or t <= tmin:
            return None
        p = o + t * d
        (pu, pv) = dominant_axis_projection(self.n, [p])[0]
        if not inside_polygon_2d(pu, pv, self.uv):
            return None
        return Hit(t, p, self.n, self.n, self.mat)


def barycentric(p, v0, v1, v2) -> tuple[float, float, float]:
    """Signed area weights (a, b, c) of p for v0, v1, v2: area(p v1 v2)/area(v0 v1 v2), ..."""
    n = cross(v1 - v0, v2 - v0)
    nn = dot(n, n)
    a = dot(n, cross(v1 - p, v2 - p)) / nn
    b = dot(n, cross(v2 - p, v0 - p)) / nn
    c = dot(n, cross(v0 - p, v1 - p)) / nn
    return a, b, c


class Triangles:
    def __init__(self, obj, mat):
        self.v = [vec(p) for p in obj["vertices"]]
        self.faces = [tuple(int(i) for i in f) for f in obj["faces"]]
        normals = obj.get("normals")
        self.vn = None if normals is None else [normalize(vec(n)) for n in normals]
        self.mat, self.bounds = mat, self.v

    def intersect(self, o, d, tmin):
        best = None
        for i0, i1, i2 in self.faces:
            v0, v1, v2 = self.v[i0], self.v[i1], self.v[i2]
            g = cross(v1 - v0, v2 - v0)
            if dot(g, g) == 0.0:
                continue  # degenerate face
            ng = normalize(g)
            t = ray_plane_t(o, d, ng, v0)
            if t is None or t <= tmin or (best is not None and t >= best.t):
                continue
            p = o + t * d
            a, b, c = barycentric(p, v0, v1, v2)
            if a < 0.0 or b < 0.0 or c < 0.0:
                continue
            ns = ng
            if self.vn is not None:
                ns = normalize(a * self.vn[i0] + b * self.vn[i1] + c * self.vn[i2])
            best = Hit(t, p, ng, ns, self.mat)
        return best


class Cone:
    """Open truncated cone: |x - axis_point(h)| = r(h), 0 <= h <= height, r linear in h."""

    def __init__(self, obj, mat):
        self.b, apex = vec(obj["base"]), vec(obj["apex"])
        self.r0, self.r1 = float(obj["base_radius"]), float(obj["apex_radius"])
        self.h = math.sqrt(dot(apex - self.b, apex - self.b))
        self.w = (apex - self.b) / self.h
        self.k = (self.r1 - self.r0) / self.h  # dr/dh
        self.mat = mat
        rmax = max(self.r0, self.r1)
        self.bounds = [self.b - rmax, self.b + rmax, apex - rmax, apex + rmax]

    def intersect(self, o, d, tmin):
        w, k = self.w, self.k
        oq = o - self.b
        oh, dh = dot(oq, w), dot(d, w)
        oqp, dqp = oq - oh * w, d - dh * w  # components perpendicular to the axis
        r_o = self.r0 + k * oh  # r(h) at t = 0; r(h(t)) = r_o + k dh t
        a = dot(dqp, dqp) - (k * dh) ** 2
        b = 2.0 * (dot(oqp, dqp) - k * dh * r_o)
        c = dot(oqp, oqp) - r_o * r_o
        for t in solve_quadratic(a, b, c):
            h = oh + t * dh
            if t > tmin and 0.0 <= h <= self.h:
                p = o + t * d
                radial = (p - self.b) - h * w
                n = normalize(radial - (self.r0 + k * h) * k * w)  # gradient of the implicit form
                return Hit(t, p, n, n, self.mat)
        return None


PRIMITIVES = {
    "sphere": Sphere,
    "plane": Plane,
    "polygon": Polygon,
    "triangles": Triangles,
    "cone": Cone,
}


# --- the scene --------------------------------------------------------------------------------


class Scene:
    def __init__(self, doc: dict):
        mats = {name: {**MATERIAL_DEFAULTS, **m} for name, m in doc["materials"].items()}
        self.objects = []
        for obj in doc["objects"]:
            if obj["type"] not in PRIMITIVES:
                raise NotImplementedError(f"reference tracer: no support for {obj['type']!r}")
            self.objects.append(PRIMITIVES[obj["type"]](obj, mats[obj["material"]]))
        self.lights = [
            (vec(lt["position"]), vec(lt.get("color", [1.0, 1.0, 1.0]))) for lt in doc["lights"]
        ]
        self.background = vec(doc["background"])
        self.ambient = vec(doc["ambient"])
        self.max_depth = int(doc.get("image", {}).get("max_depth", 5))
        for obj in self.objects:  # the primitive's magnitude, for the spawn offset
            pts = obj.bounds if len(obj.bounds) else [obj.p]
            obj.magnitude = float(np.max(np.abs(np.array(pts))))

    def intersect(self, o, d) -> Hit | None:
        """Closest hit with t > 0 (d unit)."""
        best, best_obj = None, None
        for obj in self.objects:
            h = obj.intersect(o, d, 0.0)
            if h is not None and (best is None or h.t < best.t):
                best, best_obj = h, obj
        if best is not None:
            best.obj = best_obj
            best.mag = (float(np.max(np.abs(best.point))) + float(np.max(np.abs(o))) + best.t
                        + best_obj.magnitude)  # fmt: skip
        return best

    def offset_of(self, hit: Hit) -> float:
        """How far rays leaving ``hit`` start off its surface (module docstring)."""
        return OFFSET_REL * hit.mag

    def spawn(self, hit: Hit, d) -> np.ndarray:
        """Origin of a secondary/shadow ray leaving ``hit`` in direction d."""
        side = 1.0 if dot(hit.geo_normal, d) >= 0.0 else -1.0
        return hit.point + (side * self.offset_of(hit)) * hit.geo_normal

    def in_shadow(self, hit: Hit, light_pos) -> bool:
        to_light = light_pos - hit.point
        o = self.spawn(hit, to_light)
        seg = light_pos - o
        dist = math.sqrt(dot(seg, seg))
        blocker = self.intersect(o, seg / dist)
        return blocker is not None and blocker.t < dist

    def surface_color(self, mat, p) -> np.ndarray:
        ch = mat["checker"]
        if ch is None:
            return vec(mat["color"])
        s = float(ch["size"])
        idx = math.floor(p[0] / s) + math.floor(p[1] / s) + math.floor(p[2] / s)
        return vec(mat["color"]) if idx % 2 == 0 else vec(ch["color"])

    def local(self, hit: Hit, d, n) -> np.ndarray:
        """ka C ambient + sum over unshadowed lights of [kd C max(0,N.L) + ks max(0,R.V)^s] Lc."""
        m = hit.material
        c = self.surface_color(m, hit.point)
        v = -d
        color = m["ka"] * c * self.ambient
        for pos, lcol in self.lights:
            ell = normalize(pos - hit.point)
            nl = dot(n, ell)
            if nl <= 0.0 or self.in_shadow(hit, pos):
                continue  # diffuse max(0, N.L) = 0 and no specular where N.L <= 0
            r = 2.0 * nl * n - ell
            spec = m["ks"] * max(0.0, dot(r, v)) ** m["shininess"]
            color = color + (m["kd"] * c * nl + spec) * lcol
        return color

    def trace(self, o, d, depth: int = 0) -> np.ndarray:
        hit = self.intersect(o, d)
        if hit is None:
            return self.background.copy()
        n = hit.shading_normal
        if dot(n, d) > 0.0:
            n = -n
        m = hit.material
        color = self.local(hit, d, n)
        if depth < self.max_depth:
            if m["kr"] > 0:
                r = reflect(d, n)
                color = color + m["kr"] * self.trace(self.spawn(hit, r), r, depth + 1)
            if m["kt"] > 0:
                t = transmit(d, n, relative_eta(d, hit.geo_normal, float(m["ior"])))
                color = color + m["kt"] * self.trace(self.spawn(hit, t), t, depth + 1)
        return color


# --- camera and image -------------------------------------------------------------------------


def camera_basis(cam: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(eye, u, v, n): n = normalize(eye - look_at), u = normalize(up x n), v = n x u."""
    eye = vec(cam["eye"])
    n = normalize(eye - vec(cam["look_at"]))
    u = normalize(cross(vec(cam["up"]), n))
    v = cross(n, u)
    return eye, u, v, n


def pixel_direction(cam: dict, r: int, c: int, width: int, height: int) -> np.ndarray:
    """Unit direction through the centre of pixel (row r from the top, column c from the left)."""
    _, u, v, n = camera_basis(cam)
    hh = math.tan(math.radians(float(cam["fov_y_deg"])) / 2.0)
    ww = hh * width / height
    a = -ww + 2.0 * ww * (c + 0.5) / width
    b = hh - 2.0 * hh * (r + 0.5) / height
    return normalize(a * u + b * v - n)


def reference_render(doc: dict, width=None, height=None) -> np.ndarray:
    """Render a scene-v1 document (a plain dict); float64 (height, width, 3) linear RGB."""
    image = doc.get("image", {})
    width = int(image["width"] if width is None else width)
    height = int(image["height"] if height is None else height)
    if int(image.get("spp", 1)) != 1:
        raise NotImplementedError("reference tracer: only spp = 1 (pixel centres)")
    scene = Scene(doc)
    eye = vec(doc["camera"]["eye"])
    out = np.zeros((height, width, 3))
    for r in range(height):
        for c in range(width):
            out[r, c] = scene.trace(eye, pixel_direction(doc["camera"], r, c, width, height))
    return out
