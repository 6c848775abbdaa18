"""Sanity checks of the reference tracer itself against closed forms (so the oracle is trusted)."""

import math

import numpy as np
import pytest

try:  # tests/ as a package or as a plain directory on sys.path
    from tests import reference_tracer as ref
except ImportError:  # pragma: no cover
    import reference_tracer as ref

W, H = 41, 31  # odd, so the centre pixel looks straight down -n
RC, CC = H // 2, W // 2


def scene(objects, materials, lights=None, camera=None, **extra):
    doc = {
        "format": "rayfarm/scene@1",
        "camera": camera
        or {"eye": [0, 0, 5], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 40},
        "image": {"width": W, "height": H},
        "background": [0.25, 0.5, 0.125],
        "ambient": [0.5, 1.0, 0.25],
        "lights": lights if lights is not None else [{"type": "point", "position": [2, 3, 6]}],
        "materials": materials,
        "objects": objects,
    }
    doc.update(extra)
    return doc


# (a) a single diffuse sphere, centre pixel against the hand-computed Lambert term


def test_centre_pixel_of_diffuse_sphere_is_lambert_by_hand():
    color, light_color = [0.8, 0.5, 0.2], [1.0, 0.9, 0.7]
    doc = scene(
        [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
        {"m": {"color": color, "ka": 0, "kd": 1, "ks": 0}},
        lights=[{"type": "point", "position": [2, 3, 6], "color": light_color}],
    )
    img = ref.reference_render(doc)
    assert img.shape == (H, W, 3) and img.dtype == np.float64
    # hit point (0, 0, 1), N = (0, 0, 1), L = normalize((2, 3, 5)): N.L = 5 / sqrt(38)
    expected = 1.0 * np.array(color) * (5 / math.sqrt(38)) * np.array(light_color)
    np.testing.assert_allclose(img[RC, CC], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        ref.pixel_direction(doc["camera"], RC, CC, W, H), [0, 0, -1], atol=1e-15
    )


# (b) a ray that hits nothing returns the background


def test_background_pixel_is_background_exactly():
    doc = scene(
        [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
        {"m": {"color": [1, 1, 1]}},
    )
    img = ref.reference_render(doc)
    assert np.array_equal(img[0, 0], doc["background"])
    assert np.array_equal(img[H - 1, W - 1], doc["background"])


# (c) a sphere between the plane and the light casts a shadow


def test_shadowed_plane_pixel_is_ambient_only():
    floor = {"color": [0.5, 0.75, 1.0], "ka": 0.25, "kd": 0.5, "ks": 0.5}
    doc = scene(
        [
            {"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "floor"},
            {"type": "sphere", "center": [0, 1, 0], "radius": 0.5, "material": "ball"},
        ],
        {"floor": floor, "ball": {}},
        lights=[{"type": "point", "position": [0, 4, 0]}],
        camera={"eye": [0, 3, 6], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 40},
    )
    sc = ref.Scene(doc)
    d = ref.pixel_direction(doc["camera"], RC, CC, W, H)
    hit = sc.intersect(ref.vec(doc["camera"]["eye"]), d)
    # the centre pixel sees the floor at the origin, deep inside the shadow (radius ~0.68)
    assert hit.material["kd"] == 0.5 and np.linalg.norm(hit.point) < 1e-12
    img = ref.reference_render(doc)
    expected = floor["ka"] * np.array(floor["color"]) * np.array(doc["ambient"])
    assert np.array_equal(img[RC, CC], expected)
    # outside the shadow the same floor is lit
    assert np.all(img[H - 1, CC] > expected)


# (d) a perfect mirror facing the camera shows the background


def test_mirror_plane_facing_camera_shows_background():
    doc = scene(
        [{"type": "plane", "point": [0, 0, 0], "normal": [0, 0, 1], "material": "mirror"}],
        {"mirror": {"color": [1, 1, 1], "ka": 0, "kd": 0, "ks": 0, "kr": 1}},
    )
    img = ref.reference_render(doc)
    assert np.array_equal(img, np.broadcast_to(doc["background"], img.shape))
    # with max_depth 0 (local only) the same mirror is black
    doc["image"]["max_depth"] = 0
    assert np.array_equal(ref.reference_render(doc), np.zeros((H, W, 3)))


# (e) refraction


def slab_doc():
    # front face z = 0 wound counter-clockwise seen from +z (outward +z), back face z = -1
    # wound the other way (outward -z)
    front = [[-2, -2, 0], [2, -2, 0], [2, 2, 0], [-2, 2, 0]]
    back = [[-2, -2, -1], [-2, 2, -1], [2, 2, -1], [2, -2, -1]]
    glass = {"color": [1, 1, 1], "ka": 0, "kd": 0, "ks": 0, "kt": 1, "ior": 1.5}
    return scene(
        [
            {"type": "polygon", "vertices": front, "material": "glass"},
            {"type": "polygon", "vertices": back, "material": "glass"},
        ],
        {"glass": glass},
    )


def test_ray_through_glass_slab_leaves_parallel():
    sc = ref.Scene(slab_doc())
    d0 = ref.normalize(ref.vec([0.3, -0.2, -1.0]))
    o, d = ref.vec([0.1, 0.2, 3.0]), d0
    etas = []
    for _ in range(2):
        hit = sc.intersect(o, d)
        n = hit.shading_normal if ref.dot(hit.shading_normal, d) < 0 else -hit.shading_normal
        eta = ref.relative_eta(d, hit.geo_normal, 1.5)
        etas.append(eta)
        d = ref.transmit(d, n, eta)
        o = sc.spawn(hit, d)
    assert etas == [1 / 1.5, 1.5]
    assert o[2] < -1  # left through the back face
    np.testing.assert_allclose(d, d0, rtol=0, atol=1e-12)
    assert sc.intersect(o, d) is None
    # the rendered slab (kt = 1, nothing local) shows the background everywhere
    img = ref.reference_render(slab_doc())
    np.testing.assert_allclose(img[RC, CC], slab_doc()["background"], rtol=0, atol=1e-15)


def test_snell_at_30_degrees():
    n = ref.vec([0, 0, 1])
    d = ref.vec([math.sin(math.radians(30)), 0, -math.cos(math.radians(30))])
    t = ref.refract(d, n, 1 / 1.5)
    assert abs(np.linalg.norm(t) - 1) < 1e-12
    assert abs(t[0] - math.sin(math.radians(30)) / 1.5) < 1e-12
    assert t[1] == 0 and t[2] < 0  # same plane of incidence, continues into the medium


def test_total_internal_reflection_follows_reflected_direction():
    critical = math.asin(1 / 1.5)
    n = ref.vec([0, 0, 1])  # inside the glass, leaving through a face whose normal faces us
    below = critical - 1e-3
    d_below = ref.vec([math.sin(below), 0, -math.cos(below)])
    assert ref.refract(d_below, n, 1.5) is not None
    beyond = critical + 1e-3
    d = ref.vec([math.sin(beyond), 0, -math.cos(beyond)])
    assert ref.refract(d, n, 1.5) is None
    np.testing.assert_allclose(ref.transmit(d, n, 1.5), ref.reflect(d, n), rtol=0, atol=1e-15)
    np.testing.assert_allclose(ref.reflect(d, n), [d[0], 0, -d[2]], rtol=0, atol=1e-15)


# (f) the crossing test

C_SHAPE = [(0, 0), (3, 0), (3, 1), (1, 1), (1, 2), (3, 2), (3, 3), (0, 3)]


@pytest.mark.parametrize(
    ("u", "v", "inside"),
    [
        (2.0, 1.5, False),  # in the notch
        (2.0, 0.5, True),  # lower arm
        (2.0, 2.5, True),  # upper arm
        (0.5, 1.5, True),  # spine
        (4.0, 1.5, False),
        (-1.0, 1.5, False),
        # the +u test ray passes through vertex (1, 1) and then along edge (1,1)-(3,1)
        (0.5, 1.0, True),
        (-1.0, 1.0, False),
        # the test ray runs along edge (1,2)-(3,2) / along the bottom edge / through (3,3)
        (0.5, 2.0, True),
        (-1.0, 0.0, False),
        (-1.0, 3.0, False),
    ],
)
def test_crossing_test_on_concave_c(u, v, inside):
    assert ref.inside_polygon_2d(u, v, C_SHAPE) is inside


def test_crossing_test_boundary_rule():
    # Documented rule (sign(0) = +1, strict u' > 0): the boundary is half-open. A point on an
    # edge counts inside on the low-u / high-v sides and outside on the high-u / low-v sides.
    assert ref.inside_polygon_2d(0.0, 1.5, C_SHAPE)  # left edge: inside
    assert ref.inside_polygon_2d(1.5, 3.0, C_SHAPE)  # top edge: inside
    assert not ref.inside_polygon_2d(3.0, 0.5, C_SHAPE)  # right edge: outside
    assert not ref.inside_polygon_2d(1.5, 0.0, C_SHAPE)  # bottom edge: outside


def test_concave_polygon_in_3d():
    verts = [[x, y, -1.0] for x, y in C_SHAPE]
    sc = ref.Scene(scene([{"type": "polygon", "vertices": verts, "material": "m"}], {"m": {}}))
    down = ref.vec([0, 0, -1])
    assert sc.intersect(ref.vec([2, 1.5, 1]), down) is None  # notch
    hit = sc.intersect(ref.vec([2, 0.5, 1]), down)
    assert hit is not None and abs(hit.t - 2) < 1e-15
    assert abs(abs(hit.geo_normal[2]) - 1) < 1e-15


# other primitives


def test_triangle_barycentric_normal():
    verts = [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
    normals = [[0, 0, 1], [1, 0, 0], [0, 1, 0]]
    obj = {"type": "triangles", "vertices": verts, "faces": [[0, 1, 2]], "normals": normals}
    sc = ref.Scene(scene([{**obj, "material": "m"}], {"m": {}}))
    p = ref.vec([0.2, 0.3, 0])  # weights a = 0.5, b = 0.2, c = 0.3
    hit = sc.intersect(p + ref.vec([0, 0, 1]), ref.vec([0, 0, -1]))
    np.testing.assert_allclose(hit.point, p, atol=1e-15)
    np.testing.assert_allclose(hit.shading_normal, ref.normalize(ref.vec([0.2, 0.3, 0.5])))
    np.testing.assert_allclose(hit.geo_normal, [0, 0, 1])
    del obj["normals"]
    flat = ref.Scene(scene([{**obj, "material": "m"}], {"m": {}}))
    hit = flat.intersect(p + ref.vec([0, 0, 1]), ref.vec([0, 0, -1]))
    np.testing.assert_allclose(hit.shading_normal, [0, 0, 1])
    assert flat.intersect(ref.vec([0.6, 0.6, 1]), ref.vec([0, 0, -1])) is None


def test_cylinder_and_cone():
    cyl = {"type": "cone", "base": [0, 0, 0], "base_radius": 1, "apex": [0, 2, 0], "apex_radius": 1}
    sc = ref.Scene(scene([{**cyl, "material": "m"}], {"m": {}}))
    hit = sc.intersect(ref.vec([0, 1, 5]), ref.vec([0, 0, -1]))
    assert abs(hit.t - 4) < 1e-12
    np.testing.assert_allclose(hit.geo_normal, [0, 0, 1], atol=1e-15)
    assert sc.intersect(ref.vec([0, 2.5, 5]), ref.vec([0, 0, -1])) is None  # above: open, no caps
    inside = sc.intersect(ref.vec([0, 1, 0]), ref.vec([1, 0, 0]))  # from inside the open tube
    assert abs(inside.t - 1) < 1e-12
    cone = {
        "type": "cone",
        "base": [0, 0, 0],
        "base_radius": 1,
        "apex": [0, 2, 0],
        "apex_radius": 0,
    }
    sc = ref.Scene(scene([{**cone, "material": "m"}], {"m": {}}))
    hit = sc.intersect(ref.vec([0, 1, 5]), ref.vec([0, 0, -1]))  # radius 0.5 at height 1
    assert abs(hit.t - 4.5) < 1e-12
    np.testing.assert_allclose(hit.geo_normal, ref.normalize(ref.vec([0, 0.5, 1])), atol=1e-15)


def test_rejects_spp_and_mesh():
    doc = scene([{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}], {"m": {}})
    doc["image"]["spp"] = 4
    with pytest.raises(NotImplementedError):
        ref.reference_render(doc)
    doc = scene([{"type": "mesh", "path": "x.obj", "smooth": True, "material": "m"}], {"m": {}})
    with pytest.raises(NotImplementedError):
        ref.reference_render(doc)
