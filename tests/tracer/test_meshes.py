"""Meshes: OBJ + MTL materials, one mesh in every file format, and a million-triangle mesh."""

from __future__ import annotations

import resource
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh

from tracer.loaders.meshes import (
    DEFAULT_MATERIAL,
    load_mesh,
    load_obj_with_materials,
    mtl_material,
    obj_materials,
    obj_to_objects,
    parse_mtl,
)
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.scene import Material
from tracer.world import World


def scene_doc(objects, materials, eye, look_at, width=64, height=48, fov=40.0, light=None):
    """A scene-v1 document: black background, white ambient, one point light (default: the eye)."""
    return {
        "format": "rayfarm/scene@1",
        "camera": {"eye": list(eye), "look_at": list(look_at), "up": [0, 1, 0], "fov_y_deg": fov},
        "image": {"width": width, "height": height, "spp": 1, "max_depth": 3},
        "background": [0, 0, 0],
        "ambient": [1, 1, 1],
        "lights": [{"type": "point", "position": list(light if light is not None else eye)}],
        "materials": materials,
        "objects": objects,
    }


# -- OBJ + MTL: the material mapping ---------------------------------------------------------------
MTL = """\
# every mapping rule of tracer.loaders.meshes.mtl_material, one material each
Kd 9 9 9            # before any newmtl: ignored

newmtl matte
Kd 0.5 0.25 0.125
Ka 1 1 1            # Ka is ignored: ka stays 0.1
Ks 0.5 0.5 0.5
illum 1             # no highlight

newmtl plastic
Kd 0.8 0.1 0.1
Ks 0.3              # one number: grey
Ns 50
illum 2

newmtl mirror
Kd 0.1 0.1 0.1
Ks 0.9 0.9 0.9
Ns 200
illum 3             # reflection on: kr = mean(Ks)

newmtl fresnel
Ks 0.25 0.5 0.75    # no Kd: white; mean(Ks) = 0.5
illum 5

newmtl glass
Kd 1 1 1
Ks 0.5 0.5 0.5
Ns 300
Ni 1.5
d 0.25              # kt = 1 - d
illum 7

newmtl water
Kd 0.2 0.4 0.6
Tr 0.5              # kt = Tr
Ni 1.33
illum 6             # no Ks: ks = kr = 0

newmtl dissolved
Kd 0.3 0.3 0.3
Ks 0.2 0.2 0.2
d 0.5
Ni 1.5              # illum 2 does not refract: ior 1
illum 2

newmtl both
d 0.75              # d wins over Tr
Tr 0.9
Kd spectral x.rfl   # skipped: white

newmtl halo
d -halo 0.5
Ni 1.2
illum 9             # glass: refracts

newmtl implicit
Kd 0.6 0.6 0.6
Ks 0.4 0.4 0.4      # no illum, Ks > 0: illum 2
Ns 10

newmtl shadows
Ks 0.1 0.1 0.1
illum 10            # unknown to rayfarm: as 2
"""

MTL_EXPECTED = {
    "matte": ([0.5, 0.25, 0.125], 0.0, 32.0, 0.0, 0.0, 1.0),
    "plastic": ([0.8, 0.1, 0.1], 0.3, 50.0, 0.0, 0.0, 1.0),
    "mirror": ([0.1, 0.1, 0.1], 0.9, 200.0, 0.9, 0.0, 1.0),
    "fresnel": ([1.0, 1.0, 1.0], 0.5, 32.0, 0.5, 0.0, 1.0),
    "glass": ([1.0, 1.0, 1.0], 0.5, 300.0, 0.5, 0.75, 1.5),
    "water": ([0.2, 0.4, 0.6], 0.0, 32.0, 0.0, 0.5, 1.33),
    "dissolved": ([0.3, 0.3, 0.3], 0.2, 32.0, 0.0, 0.5, 1.0),
    "both": ([1.0, 1.0, 1.0], 0.0, 32.0, 0.0, 0.25, 1.0),
    "halo": ([1.0, 1.0, 1.0], 0.0, 32.0, 0.0, 0.5, 1.2),
    "implicit": ([0.6, 0.6, 0.6], 0.4, 10.0, 0.0, 0.0, 1.0),
    "shadows": ([1.0, 1.0, 1.0], 0.1, 32.0, 0.0, 0.0, 1.0),
}

EXTRA_MTL = "newmtl extra\nKd 0 1 0\nillum 1\n"
OUTSIDE_MTL = "newmtl outside\nKd 1 0 1\n"

# A 2x1 strip of unit quads in z = 0 (faces before any usemtl, a quad, an unknown material) and a
# mtllib line naming two files plus one outside the OBJ's folder.
OBJ = """\
mtllib materials.mtl extra.mtl
mtllib ../outside.mtl
v 0 0 0
v 1 0 0
v 2 0 0
v 0 1 0
v 1 1 0
v 2 1 0
f 1 2 5
usemtl plastic
f 2 3 6 5
usemtl nosuch
f 1 5 4
"""


@pytest.fixture
def obj_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "model"
    folder.mkdir()
    (folder / "materials.mtl").write_text(MTL)
    (folder / "extra.mtl").write_text(EXTRA_MTL)
    (tmp_path / "outside.mtl").write_text(OUTSIDE_MTL)
    (folder / "strip.obj").write_text(OBJ)
    return folder


def test_mtl_materials_map_exactly(obj_dir):
    mats = obj_materials(obj_dir / "strip.obj")
    expected = {
        name: {"color": c, "ka": 0.1, "kd": 1.0, "ks": ks, "shininess": n, "kr": kr, "kt": kt,
               "ior": ior}
        for name, (c, ks, n, kr, kt, ior) in MTL_EXPECTED.items()
    }  # fmt: skip
    expected["extra"] = {"color": [0.0, 1.0, 0.0], "ka": 0.1, "kd": 1.0, "ks": 0.0,
                         "shininess": 32.0, "kr": 0.0, "kt": 0.0, "ior": 1.0}  # fmt: skip
    assert mats == expected  # both mtllib files; ../outside.mtl skipped
    for m in mats.values():
        Material.model_validate(m)  # valid scene-v1 materials


def test_parse_mtl_keeps_raw_values():
    raw = parse_mtl(MTL)
    assert raw["plastic"] == {"kd": (0.8, 0.1, 0.1), "ks": (0.3, 0.3, 0.3), "ns": 50.0, "illum": 2}
    assert raw["both"] == {"d": 0.75, "tr": 0.9}
    assert raw["halo"] == {"d": 0.5, "ni": 1.2, "illum": 9}
    assert mtl_material({}) == {"color": [1.0, 1.0, 1.0], "ka": 0.1, "kd": 1.0, "ks": 0.0,
                                "shininess": 32.0, "kr": 0.0, "kt": 0.0, "ior": 1.0}  # fmt: skip


def test_obj_without_mtllib_has_no_materials(tmp_path):
    (tmp_path / "t.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl x\nf 1 2 3\n")
    assert obj_materials(tmp_path / "t.obj") == {}
    v, f, n, names = load_obj_with_materials(tmp_path / "t.obj")
    assert names.tolist() == [DEFAULT_MATERIAL] and f.shape == (1, 3)


def _triangles(v: np.ndarray, f: np.ndarray) -> list:
    """The triangles as sorted tuples of corner coordinates (order-free comparison)."""
    return sorted(tuple(map(tuple, sorted(c.tolist()))) for c in v[f])


@pytest.mark.parametrize("smooth", [True, False])
def test_load_obj_with_materials_groups_faces(obj_dir, smooth):
    path = obj_dir / "strip.obj"
    v, f, n, names = load_obj_with_materials(path, {"translate": [0, 0, 1]}, smooth)
    # groups in order of first use: default (faces before usemtl and 'nosuch'), then plastic
    assert names.tolist() == [DEFAULT_MATERIAL] * 2 + ["plastic"] * 2
    mv, mf, mn = load_mesh(path, {"translate": [0, 0, 1]}, smooth)
    assert _triangles(v, f) == _triangles(mv, mf)  # same geometry as a `mesh` object
    assert (n is None) == (not smooth)
    if smooth:
        np.testing.assert_allclose(n, np.tile([0.0, 0.0, 1.0], (len(v), 1)))
    corners = v[f]
    plastic = corners[names == "plastic"]
    assert plastic[..., 0].min() == 1.0 and plastic[..., 0].max() == 2.0  # the right-hand quad
    assert (corners[..., 2] == 1.0).all()


def test_obj_to_objects_renders_each_material(obj_dir):
    objects, materials = obj_to_objects(obj_dir / "strip.obj", prefix="strip.")
    assert [o["material"] for o in objects] == ["strip." + DEFAULT_MATERIAL, "strip.plastic"]
    assert materials["strip.plastic"] == obj_materials(obj_dir / "strip.obj")["plastic"]
    assert materials["strip." + DEFAULT_MATERIAL] == {}  # scene-v1's defaults
    assert [len(o["faces"]) for o in objects] == [2, 2]
    assert [len(o["vertices"]) for o in objects] == [4, 4]  # each object only its own vertices
    # the view spans x in [-0.2, 2.2] (20 pixels per unit) and y in [0.1, 0.9]
    fov = 2.0 * np.degrees(np.arctan(0.4 / 3.0))
    doc = scene_doc(objects, materials, [1, 0.5, 3], [1, 0.5, 0], width=48, height=16, fov=fov)
    img = render_image(World(load_scene(doc)), tile_size=16)
    assert np.isfinite(img).all()
    left, right = img[2:14, 6:22], img[2:14, 26:42]  # inside the left and the right quad
    # default material: white, kd 0.9; plastic: Kd (0.8, 0.1, 0.1), kd 1 and a highlight
    assert (left[..., 0] > 0.5).all() and np.allclose(left[..., 0], left[..., 2])
    assert (right[..., 0] > 3 * right[..., 2]).all()


# -- one mesh in every format ----------------------------------------------------------------------
FORMATS = ("obj", "ply", "stl", "glb", "gltf")


@pytest.fixture(scope="module")
def small_mesh() -> trimesh.Trimesh:
    """An icosphere (320 faces) with coordinates on a 1/64 grid, made lumpy so that smooth normals
    matter. Such coordinates are exact in float32 (STL, glTF/GLB and trimesh's PLY store float32
    or float64) and in OBJ's decimal text, so every format carries the same numbers."""
    ico = trimesh.creation.icosphere(subdivisions=2)
    v = np.asarray(ico.vertices) * (1.0 + 0.15 * np.sin(5.0 * np.asarray(ico.vertices)[:, :1]))
    return trimesh.Trimesh(np.round(v * 64.0) / 64.0, ico.faces, process=False)


@pytest.mark.parametrize("smooth", [True, False])
def test_obj_ply_stl_gltf_glb_render_the_same_image(small_mesh, tmp_path, smooth):
    """All five files render bit-identical images through `type: mesh`.

    The same triangles in the same order: trimesh writes the faces in order in every format and
    no format reorders them on reading (glTF/GLB keep trimesh's vertex and index buffers as
    they are). STL stores three unshared vertices per face; with ``smooth`` the loader merges
    identical positions (first-occurrence order), and area-weighted normals do not depend on the
    vertex numbering, so even the smooth normals are bit-identical. Without ``smooth`` only the
    corners matter."""
    images = {}
    for ext in FORMATS:
        folder = tmp_path / ext
        folder.mkdir()
        small_mesh.export(folder / f"ball.{ext}")  # glTF also writes its .bin buffers beside it
        obj = {"type": "mesh", "path": f"ball.{ext}", "smooth": smooth, "material": "m",
               "transform": {"rotate_deg": [10, 20, 0], "translate": [0, 0, -0.5]}}  # fmt: skip
        materials = {"m": {"color": [0.9, 0.6, 0.3], "ks": 0.5, "shininess": 20, "kr": 0.3}}
        doc = scene_doc([obj], materials, eye=[0, 0.5, 4], look_at=[0, 0, 0], light=[3, 4, 5])
        images[ext] = render_image(World(load_scene(doc, base_dir=folder)), tile_size=16)
    ref = images["obj"]
    assert np.isfinite(ref).all() and (ref.max(axis=2) > 0).mean() > 0.2
    for ext in FORMATS[1:]:
        assert np.array_equal(images[ext], ref), ext


# -- a million triangles ---------------------------------------------------------------------------
def bumpy_sphere() -> trimesh.Trimesh:
    """A closed, non-convex mesh of 81,920 triangles (the size of a scanned model such as the
    Stanford bunny's 69,451): an icosphere of radius 0.08 whose vertices move along their radius
    by up to 15 % (a product of sines), so that its silhouette has dents and bumps."""
    mesh = trimesh.creation.icosphere(subdivisions=6, radius=1.0)
    v = mesh.vertices
    bump = 1.0 + 0.15 * np.sin(7 * v[:, 0]) * np.sin(5 * v[:, 1]) * np.sin(6 * v[:, 2] + 1)
    return trimesh.Trimesh(0.08 * v * bump[:, None], mesh.faces, process=False)


@pytest.mark.slow
def test_million_triangle_mesh_loads_and_renders(tmp_path, record_property):
    """A mesh of 81,920 triangles (bumpy_sphere) subdivided twice: 1,310,720 triangles, written
    as binary PLY and rendered at 64x48 through a `mesh` object. Midpoint subdivision keeps the
    surface where it was, so the big mesh must cover the same pixels as the original mesh does
    (up to pixels on silhouette edges). Timings and peak RSS go to the test's properties and
    stdout (pytest -s)."""
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0 = time.perf_counter()
    base = bumpy_sphere()
    big = base.subdivide().subdivide()
    assert len(big.faces) == 16 * len(base.faces) > 1_000_000
    big.export(tmp_path / "big.ply")  # binary PLY
    t_write = time.perf_counter() - t0
    lo, hi = big.bounds
    centre = (lo + hi) / 2.0
    eye = centre + [0.0, 0.0, 0.4]

    def doc(path: str) -> dict:
        obj = {"type": "mesh", "path": path, "material": "clay"}
        mats = {"clay": {"color": [0.9, 0.8, 0.7], "ks": 0.3, "shininess": 30}}
        return scene_doc([obj], mats, eye=eye, look_at=centre, light=eye + [0.3, 0.3, 0.0])

    t0 = time.perf_counter()
    scene = load_scene(doc("big.ply"), base_dir=tmp_path)
    t_load = time.perf_counter() - t0
    t0 = time.perf_counter()
    world = World(scene)  # reads the PLY, smooths, builds the Embree BVH
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    img = render_image(world, tile_size=16)
    t_render = time.perf_counter() - t0
    rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    assert world.prims.n_triangles == len(big.faces)
    del world

    assert img.shape == (48, 64, 3) and np.isfinite(img).all()
    hit = img.max(axis=2) > 0.0  # black background; ambient makes every hit non-zero
    assert 0.1 < hit.mean() < 0.7
    (tmp_path / "orig").mkdir()
    base.export(tmp_path / "orig" / "base.ply")
    orig = render_image(World(load_scene(doc("base.ply"), base_dir=tmp_path / "orig")), 16)
    orig_hit = orig.max(axis=2) > 0.0
    assert (hit != orig_hit).sum() <= 0.01 * hit.size, (hit != orig_hit).sum()

    note = {
        "triangles": len(big.faces),
        "subdivide+write_s": round(t_write, 2),
        "load_s": round(t_load, 3),
        "build_s": round(t_build, 2),
        "render_s": round(t_render, 2),
        "peak_rss_mib": round(rss1),
        "peak_rss_before_mib": round(rss0),
        "coverage": round(float(hit.mean()), 3),
    }
    for key, value in note.items():
        record_property(key, value)
    print(f"\nmillion-triangle mesh: {note}")
