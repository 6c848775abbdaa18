"""Tests for the scene-v1 models, loader, hash and mesh loading."""

import copy
import json
import math
import pickle
from pathlib import Path

import numpy as np
import pytest
import trimesh
import yaml

from tracer.identity import canonical_json, mesh_files, scene_hash
from tracer.loaders.meshes import load_mesh, object_arrays, transform_matrix, triangles_arrays
from tracer.loading import load_scene
from tracer.scene import Material, Mesh, MeshTransform, Scene, SceneError, Sphere

MINIMAL = {
    "format": "rayfarm/scene@1",
    "camera": {"eye": [0, 0, 5], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 45},
    "image": {"width": 64, "height": 48},
    "background": [0, 0, 0],
    "ambient": [1, 1, 1],
    "lights": [{"type": "point", "position": [5, 5, 5]}],
    "materials": {"m": {}},
    "objects": [{"type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m"}],
}

# The spec's example, with the bunny replaced by meshes/tri.obj (written by the `spec_dir` fixture).
SPEC_EXAMPLE = """
{
  "format": "rayfarm/scene@1",
  "camera":  {"eye": [0, 1, 6], "look_at": [0, 0.5, 0], "up": [0, 1, 0], "fov_y_deg": 40},
  "image":   {"width": 640, "height": 480, "spp": 1, "max_depth": 5, "seed": 0},
  "background": [0.05, 0.05, 0.1],
  "ambient":    [1, 1, 1],
  "lights":  [{"type": "point", "position": [5, 8, 6], "color": [1, 1, 1]}],
  "materials": {
    "floor":  {"color": [0.9, 0.9, 0.9], "ka": 0.1, "kd": 0.8,
               "checker": {"color": [0.1, 0.1, 0.1], "size": 1.0}},
    "mirror": {"color": [0.1, 0.1, 0.1], "ka": 0.0, "kd": 0.1, "ks": 0.8, "shininess": 200,
               "kr": 0.9},
    "glass":  {"color": [1, 1, 1], "ka": 0.0, "kd": 0.0, "ks": 0.6, "shininess": 300, "kr": 0.1,
               "kt": 0.9, "ior": 1.5}
  },
  "objects": [
    {"type": "plane",    "point": [0, -0.001, 0], "normal": [0, 1, 0], "material": "floor"},
    {"type": "sphere",   "center": [-1, 1, 0], "radius": 1, "material": "mirror"},
    {"type": "polygon",  "vertices": [[1, 0, -1], [3, 0, -1], [3, 2, -1], [2, 1, -1], [1, 2, -1]],
                         "material": "floor"},
    {"type": "triangles","vertices": [[0,0,1],[1,0,1],[0,1,1]], "faces": [[0,1,2]],
                         "normals": [[0,0,1],[0,0,1],[0,0,1]], "material": "glass"},
    {"type": "mesh",     "path": "meshes/tri.obj", "smooth": true, "material": "glass",
                         "transform": {"scale": 1.0, "rotate_deg": [0, 0, 0],
                                       "translate": [0, 0, 0]}}
  ]
}
"""

TRI_OBJ = "v 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n"


def doc(**changes):
    """A deep copy of MINIMAL with top-level keys replaced."""
    d = copy.deepcopy(MINIMAL)
    d.update(copy.deepcopy(changes))
    return d


def error_text(source, **kwargs) -> str:
    with pytest.raises(SceneError) as info:
        load_scene(source, **kwargs)
    return str(info.value)


@pytest.fixture
def spec_dir(tmp_path: Path) -> Path:
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "tri.obj").write_text(TRI_OBJ)
    (tmp_path / "scene.json").write_text(SPEC_EXAMPLE)
    return tmp_path


# -- valid documents -------------------------------------------------------------------------------
def test_minimal_scene_fills_in_defaults():
    scene = load_scene(MINIMAL)
    assert scene.format == "rayfarm/scene@1"
    assert (scene.image.spp, scene.image.max_depth, scene.image.seed) == (1, 5, 0)
    assert scene.lights[0].color == (1.0, 1.0, 1.0)
    m = scene.materials["m"]
    assert m.color == (1.0, 1.0, 1.0)
    assert (m.ka, m.kd, m.ks, m.shininess, m.kr, m.kt, m.ior) == (
        0.1,
        0.9,
        0.0,
        32.0,
        0.0,
        0.0,
        1.0,
    )
    assert m.checker is None
    assert isinstance(scene.objects[0], Sphere)
    assert scene.camera.eye == (0.0, 0.0, 5.0)
    assert scene.base_dir is None


def test_models_are_frozen():
    scene = load_scene(MINIMAL)
    with pytest.raises(ValueError):
        scene.image.width = 10  # type: ignore[misc]


def test_spec_example_loads(spec_dir: Path):
    scene = load_scene(spec_dir / "scene.json")
    assert scene.base_dir == spec_dir.absolute()
    assert [o.type for o in scene.objects] == ["plane", "sphere", "polygon", "triangles", "mesh"]
    assert scene.materials["glass"].ior == 1.5
    assert scene.materials["floor"].checker.size == 1.0
    mesh = scene.objects[4]
    assert isinstance(mesh, Mesh) and mesh.smooth and mesh.transform == MeshTransform()
    assert scene.mesh_path(4) == (spec_dir / "meshes" / "tri.obj").resolve()
    v, f, n = object_arrays(scene, 4)
    assert v.shape == (3, 3) and f.tolist() == [[0, 1, 2]]
    np.testing.assert_allclose(n, np.full((3, 3), 1 / math.sqrt(3)))
    v, f, n = object_arrays(scene, 3)
    assert f.dtype == np.int32 and n.tolist() == [[0.0, 0.0, 1.0]] * 3


def test_source_kinds_agree(spec_dir: Path):
    text = (spec_dir / "scene.json").read_text()
    from_path = load_scene(spec_dir / "scene.json")
    from_str_path = load_scene(str(spec_dir / "scene.json"))
    from_text = load_scene(text, base_dir=spec_dir)
    from_bytes = load_scene(text.encode(), base_dir=spec_dir)
    from_dict = load_scene(json.loads(text), base_dir=spec_dir)
    for other in (from_str_path, from_text, from_bytes, from_dict):
        assert other == from_path
        assert scene_hash(other) == scene_hash(from_path)


def test_yaml_loads_the_same_scene_as_json(spec_dir: Path):
    data = json.loads(SPEC_EXAMPLE)
    (spec_dir / "scene.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    (spec_dir / "scene.yml").write_text(yaml.safe_dump(data, default_flow_style=True))
    from_json = load_scene(spec_dir / "scene.json")
    assert load_scene(spec_dir / "scene.yaml") == from_json
    assert load_scene(spec_dir / "scene.yml") == from_json
    assert load_scene(yaml.safe_dump(data), base_dir=spec_dir) == from_json


def test_yaml_exponent_without_dot_is_a_number():
    text = yaml.safe_dump(doc()).replace("fov_y_deg: 45", "fov_y_deg: 4.5e1")
    assert load_scene(text).camera.fov_y_deg == 45.0
    text = yaml.safe_dump(doc()).replace("radius: 1", "radius: 1e0")
    assert load_scene(text).objects[0].radius == 1.0


def test_canonical_json_round_trips():
    scene = load_scene(MINIMAL)
    again = load_scene(canonical_json(scene))
    assert again == scene
    assert canonical_json(again) == canonical_json(scene)


# -- errors ----------------------------------------------------------------------------------------
def test_scene_error_structure():
    d = doc()
    d["objects"][0]["material"] = "glas"
    with pytest.raises(SceneError) as info:
        load_scene(d)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.errors == [
        {"loc": "objects.0.material", "msg": "unknown material 'glas' (known: m)"}
    ]
    assert str(err) == "objects.0.material: unknown material 'glas' (known: m)"
    again = pickle.loads(pickle.dumps(err))
    assert again.errors == err.errors


def test_unknown_material_lists_known_ones(spec_dir: Path):
    data = json.loads(SPEC_EXAMPLE)
    data["objects"][2]["material"] = "glas"
    text = error_text(data, base_dir=spec_dir)
    assert text == "objects.2.material: unknown material 'glas' (known: floor, glass, mirror)"


def test_unknown_top_level_key():
    text = error_text(doc(backgroud=[0, 0, 0]))
    assert "backgroud: unknown key 'backgroud'" in text
    assert "background" in text  # the suggestion


@pytest.mark.parametrize(
    ("where", "key", "path"),
    [
        ("camera", "fov", "camera.fov"),
        ("image", "samples", "image.samples"),
        ("lights.0", "intensity", "lights.0.intensity"),
        ("materials.m", "kdd", "materials.m.kdd"),
        ("objects.0", "radiuss", "objects.0.radiuss"),
    ],
)
def test_unknown_nested_key(where: str, key: str, path: str):
    d = doc()
    node = d
    for part in where.split("."):
        node = node[int(part)] if isinstance(node, list) else node[part]
    node[key] = 1
    assert f"{path}: unknown key '{key}'" in error_text(d)


def test_unknown_key_in_checker_and_transform(tmp_path: Path):
    d = doc(materials={"m": {"checker": {"color": [0, 0, 0], "size": 1, "sz": 2}}})
    assert "materials.m.checker.sz: unknown key" in error_text(d)
    mesh = {"type": "mesh", "path": "a.obj", "material": "m", "transform": {"rotate": [0, 0, 0]}}
    assert "objects.0.transform.rotate: unknown key" in error_text(doc(objects=[mesh]))


def test_nan_in_a_dict():
    d = doc()
    d["objects"][0]["radius"] = float("nan")
    assert "objects.0.radius" in error_text(d)
    d = doc()
    d["camera"]["eye"] = [0, float("nan"), 5]
    assert "camera.eye.1" in error_text(d)


def test_nan_as_yaml_token():
    text = yaml.safe_dump(doc()).replace("radius: 1", "radius: .nan")
    assert ".nan" in text
    assert "objects.0.radius" in error_text(text)


def test_nan_as_json_token():
    text = json.dumps(doc()).replace('"radius": 1', '"radius": NaN')
    assert "NaN" in text
    assert "objects.0.radius" in error_text(text)


def test_infinity():
    d = doc()
    d["lights"][0]["position"] = [float("inf"), 0, 0]
    assert "lights.0.position.0" in error_text(d)
    text = json.dumps(doc()).replace('"fov_y_deg": 45', '"fov_y_deg": -Infinity')
    assert "camera.fov_y_deg" in error_text(text)
    text = yaml.safe_dump(doc()).replace("width: 64", "width: .inf")
    assert "image.width" in error_text(text)


def test_missing_material():
    d = doc()
    d["objects"].append({"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0], "material": "x"})
    assert "objects.1.material: unknown material 'x'" in error_text(d)


def test_zero_length_plane_normal():
    plane = {"type": "plane", "point": [0, 0, 0], "normal": [0, 0, 0], "material": "m"}
    assert "objects.1.normal" in error_text(doc(objects=[MINIMAL["objects"][0], plane]))


def test_zero_length_up():
    d = doc()
    d["camera"]["up"] = [0, 0, 0]
    assert "camera.up" in error_text(d)


def test_eye_equals_look_at():
    d = doc()
    d["camera"]["look_at"] = [0, 0, 5]
    assert "camera.look_at" in error_text(d)


def test_up_parallel_to_view_direction():
    d = doc()
    d["camera"]["up"] = [0, 0, -2]
    text = error_text(d)
    assert "camera.up" in text and "parallel" in text


def test_non_planar_polygon():
    poly = {"type": "polygon", "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0.01], [0, 1, 0]]}
    text = error_text(doc(objects=[{**poly, "material": "m"}]))
    assert "objects.0.vertices" in text and "coplanar" in text


def test_planar_concave_polygon_at_any_scale():
    verts = [[1, 0, -1], [3, 0, -1], [3, 2, -1], [2, 1, -1], [1, 2, -1]]
    for scale in (1e-6, 1.0, 1e6):
        poly = {"type": "polygon", "vertices": (np.array(verts) * scale).tolist(), "material": "m"}
        load_scene(doc(objects=[poly]))


def test_two_vertex_polygon():
    poly = {"type": "polygon", "vertices": [[0, 0, 0], [1, 0, 0]], "material": "m"}
    assert "objects.0.vertices" in error_text(doc(objects=[poly]))


def test_collinear_polygon():
    poly = {"type": "polygon", "vertices": [[0, 0, 0], [1, 1, 1], [2, 2, 2]], "material": "m"}
    text = error_text(doc(objects=[poly]))
    assert "objects.0.vertices" in text and "degenerate" in text


def test_triangles_face_index_out_of_range():
    tri = {"type": "triangles", "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "material": "m"}
    text = error_text(doc(objects=[{**tri, "faces": [[0, 1, 2], [0, 1, 3]]}]))
    assert "objects.0.faces.1.2" in text and "out of range" in text
    text = error_text(doc(objects=[{**tri, "faces": [[0, 1, 2]], "normals": [[0, 0, 1]]}]))
    assert "objects.0.normals" in text


@pytest.mark.parametrize("path", ["../outside.obj", "meshes/../../x.obj", "/etc/x.obj", "C:/x.obj"])
def test_mesh_path_must_stay_inside(path: str):
    mesh = {"type": "mesh", "path": path, "material": "m"}
    assert "objects.1.path" in error_text(doc(objects=[MINIMAL["objects"][0], mesh]))


def test_discriminator_tag_is_dropped_from_paths():
    d = doc()
    d["objects"][0]["radius"] = -1
    text = error_text(d)
    assert text.startswith("objects.0.radius:")
    assert "sphere" not in text
    assert "objects.0.type: unknown object type 'cube'" in error_text(
        doc(objects=[{"type": "cube", "material": "m"}])
    )


def test_other_field_errors():
    d = doc()
    d["materials"]["m"]["kt"] = -0.5
    assert "materials.m.kt" in error_text(d)
    d = doc()
    d["camera"]["eye"] = [0, 5]
    assert "camera.eye: expected a list of 3 numbers" in error_text(d)
    assert "format" in error_text(doc(format="rayfarm/scene@2"))
    assert "background" in error_text(doc(background=[-1, 0, 0]))
    d = doc()
    del d["camera"]["fov_y_deg"]
    assert "camera.fov_y_deg" in error_text(d)
    d = doc()
    d["image"]["width"] = True
    assert "image.width" in error_text(d)
    cone = {"type": "cone", "base": [0, 0, 0], "base_radius": 0, "apex": [0, 0, 0]}
    text = error_text(doc(objects=[{**cone, "apex_radius": 0, "material": "m"}]))
    assert "objects.0.apex_radius" in text and "objects.0.apex:" in text
    mesh = {"type": "mesh", "path": "a.obj", "material": "m", "transform": {"scale": [1, 0, 1]}}
    assert "objects.0.transform.scale.1" in error_text(doc(objects=[mesh]))


def test_malformed_json_names_the_line(tmp_path: Path):
    path = tmp_path / "bad.json"
    path.write_text('{\n  "format": "rayfarm/scene@1",\n  "camera": {,\n}\n')
    text = error_text(path)
    assert "line 3" in text and "bad.json" in text


def test_malformed_yaml_names_the_line(tmp_path: Path):
    path = tmp_path / "bad.yaml"
    path.write_text("format: rayfarm/scene@1\ncamera:\n  eye: [0, 1\n  up: [0, 1, 0]\n")
    assert "line 4" in error_text(path)
    assert "line 2" in error_text("a: 1\na: 2\n")  # duplicate keys are errors too


def test_missing_file_and_non_mapping(tmp_path: Path):
    assert "not found" in error_text(tmp_path / "nope.json")
    assert "mapping" in error_text("[1, 2, 3]")


# -- with_image, hash ------------------------------------------------------------------------------
def test_with_image(spec_dir: Path):
    scene = load_scene(spec_dir / "scene.json")
    small = scene.with_image(width=32, height=24, spp=4, max_depth=None)
    assert (small.image.width, small.image.height, small.image.spp) == (32, 24, 4)
    assert small.image.max_depth == 5 and small.image.seed == 0
    assert small.base_dir == scene.base_dir and small.objects == scene.objects
    assert scene.image.width == 640  # the original is unchanged
    with pytest.raises(SceneError, match="image.width"):
        scene.with_image(width=0)
    with pytest.raises(SceneError, match="image.max_depth"):
        scene.with_image(max_depth=-1)


def test_scene_hash_ignores_key_order_and_whitespace(spec_dir: Path):
    data = json.loads(SPEC_EXAMPLE)
    reordered = json.loads(json.dumps(data, sort_keys=True))
    reordered = dict(reversed(list(reordered.items())))
    a = load_scene(json.dumps(data, indent=8), base_dir=spec_dir)
    b = load_scene(json.dumps(reordered, separators=(",", ":")), base_dir=spec_dir)
    c = load_scene(yaml.safe_dump(data), base_dir=spec_dir)
    assert scene_hash(a) == scene_hash(b) == scene_hash(c)
    assert len(scene_hash(a)) == 64
    # defaults spelled out or left out: the same document
    explicit = doc(image={"width": 64, "height": 48, "spp": 1, "max_depth": 5, "seed": 0})
    assert scene_hash(load_scene(explicit)) == scene_hash(load_scene(MINIMAL))
    assert scene_hash(load_scene(MINIMAL)) != scene_hash(load_scene(MINIMAL).with_image(spp=2))


def test_scene_hash_changes_with_mesh_bytes(spec_dir: Path):
    scene = load_scene(spec_dir / "scene.json")
    before = scene_hash(scene)
    assert [loc for loc, _ in mesh_files(scene)] == ["objects.4.path"]
    (spec_dir / "meshes" / "tri.obj").write_text(TRI_OBJ.replace("v 1 0 0", "v 2 0 0"))
    assert scene_hash(scene) != before
    (spec_dir / "meshes" / "tri.obj").unlink()
    with pytest.raises(SceneError, match="objects.4.path"):
        scene_hash(scene)


# -- meshes ----------------------------------------------------------------------------------------
def _obj(tmp_path: Path, *vertices: tuple[float, float, float]) -> Path:
    path = tmp_path / "m.obj"
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in vertices]
    lines += [f"f {i + 1} {i + 2} {i + 3}" for i in range(0, len(vertices) - 2, 3)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_load_mesh_scale_then_rotate_then_translate(tmp_path: Path):
    path = _obj(tmp_path, (1, 0, 0), (0, 1, 0), (0, 0, 1))
    t = MeshTransform(scale=2, rotate_deg=(0, 0, 90), translate=(0, 0, 5))
    v, f, n = load_mesh(path, t, False)
    assert n is None and v.dtype == np.float64 and f.dtype == np.int32
    np.testing.assert_allclose(v[0], [0, 2, 5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(v[1], [-2, 0, 5], rtol=0, atol=1e-12)
    # X is applied before Y: (0,1,0) -Rx90-> (0,0,1) -Ry90-> (1,0,0)
    v, _, _ = load_mesh(path, {"rotate_deg": [90, 90, 0]}, False)
    np.testing.assert_allclose(v[1], [1, 0, 0], rtol=0, atol=1e-12)


def test_load_mesh_matches_the_matrix_and_normals_use_inverse_transpose(tmp_path: Path):
    tri = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    path = _obj(tmp_path, *map(tuple, tri))
    t = MeshTransform(scale=(2, 1, 0.5), rotate_deg=(30, 45, 60), translate=(1, 2, 3))
    v, f, n = load_mesh(path, t, True)

    def rot(axis: int, deg: float) -> np.ndarray:
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        r = np.eye(3)
        r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
        return r

    m = rot(2, 60) @ rot(1, 45) @ rot(0, 30) @ np.diag([2, 1, 0.5])
    np.testing.assert_allclose(v, tri @ m.T + [1, 2, 3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(transform_matrix(t)[:3, :3], m, rtol=0, atol=1e-12)
    # the transformed normal is the true normal of the transformed triangle
    true = np.cross(v[1] - v[0], v[2] - v[0])
    true /= np.linalg.norm(true)
    np.testing.assert_allclose(n, np.tile(true, (3, 1)), rtol=0, atol=1e-12)
    # scaling alone: (1,1,1)/sqrt3 scaled by (2,1,1) -> (1,2,2)/3, not the naively scaled normal
    _, _, n = load_mesh(path, {"scale": [2, 1, 1]}, True)
    np.testing.assert_allclose(n[0], [1 / 3, 2 / 3, 2 / 3], rtol=0, atol=1e-12)


def test_smooth_merges_vertices(tmp_path: Path):
    box = trimesh.creation.box()
    path = tmp_path / "box.stl"
    box.export(path)
    v, f, n = load_mesh(path, None, False)
    assert v.shape == (36, 3) and f.shape == (12, 3) and n is None
    v, f, n = load_mesh(path, None, True)
    assert v.shape == (8, 3) and f.shape == (12, 3)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    assert (np.einsum("ij,ij->i", n, v) > 0).all()  # outward


def test_vertex_normals_are_area_weighted(tmp_path: Path):
    # vertex 0 is shared by a big triangle facing +z (area 50) and a small one facing -x (0.5);
    # both have a right angle there, so angle weighting would give (-1, 0, 1)/sqrt(2)
    path = tmp_path / "two.obj"
    path.write_text("v 0 0 0\nv 10 0 0\nv 0 10 0\nv 0 0 1\nv 0 1 0\nf 1 2 3\nf 1 4 5\n")
    _, _, n = load_mesh(path, None, True)
    expected = np.array([-1.0, 0.0, 100.0]) / math.hypot(1.0, 100.0)
    np.testing.assert_allclose(n[0], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(n[1], [0, 0, 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(n[3], [-1, 0, 0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("ext", ["obj", "ply", "stl", "glb"])
def test_mesh_formats_load_with_the_same_triangle_count(tmp_path: Path, ext: str):
    sphere = trimesh.creation.icosphere(subdivisions=2)
    path = tmp_path / f"sphere.{ext}"
    sphere.export(path)
    for smooth in (True, False):
        v, f, n = load_mesh(path, None, smooth)
        assert f.shape == (len(sphere.faces), 3)
        assert f.min() >= 0 and f.max() < len(v)
    assert len(v) >= len(sphere.vertices)
    v, f, n = load_mesh(path, None, True)
    assert len(v) == len(sphere.vertices)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    assert (np.einsum("ij,ij->i", n, v) > 0).all()  # outward on a sphere about the origin


def test_load_mesh_errors_name_the_object_and_file(tmp_path: Path):
    with pytest.raises(SceneError) as info:
        load_mesh(tmp_path / "missing.obj", None, True, loc="objects.4")
    assert "objects.4.path" in str(info.value) and "missing.obj" in str(info.value)
    (tmp_path / "junk.ply").write_bytes(b"not a ply file at all")
    with pytest.raises(SceneError, match="objects.2.path.*junk.ply"):
        load_mesh(tmp_path / "junk.ply", None, True, loc="objects.2")


def test_triangles_arrays_normalises_normals():
    scene = load_scene(
        doc(
            objects=[
                {
                    "type": "triangles",
                    "vertices": [[0, 0, 0], [1, 0, 0], [0, 1, 0]],
                    "faces": [[0, 1, 2]],
                    "normals": [[0, 0, 2], [0, 0, 1], [0, 3, 4]],
                    "material": "m",
                }
            ]
        )
    )
    v, f, n = triangles_arrays(scene.objects[0])
    assert v.dtype == np.float64 and f.dtype == np.int32 and f.shape == (1, 3)
    np.testing.assert_allclose(n, [[0, 0, 1], [0, 0, 1], [0, 0.6, 0.8]])
    no_normals = scene.objects[0].model_copy(update={"normals": None})
    assert triangles_arrays(no_normals)[2] is None


def test_material_model_defaults_directly():
    assert Material() == Material.model_validate({})
    with pytest.raises(ValueError):
        Scene.model_validate({**MINIMAL, "extra": 1})
