"""The array paths of loading (issue 13): NFF runs read in batches, a document's objects validated
as columns (tracer/object_table.py). Errors must name the same line and field as entity-by-entity
reading and per-object pydantic validation did, wherever in a long file they are."""

from __future__ import annotations

import json

import pytest
from pydantic import TypeAdapter

from tracer.identity import canonical_json
from tracer.loading import load_scene
from tracer.scene import Object, SceneError

HEAD = "v\nfrom 0 0 -5\nat 0 0 0\nup 0 1 0\nangle 40\nhither 1\nresolution 8 8\nl 0 9 -9\n"
MATTE = "f 1 1 1 1 0 100000 0 0\n"
N = 60_000
BAD = 50_000  # the polygon (object index) with the problem


def _tri(k: int) -> list[list[float]]:
    x = float(k % 300)
    y = float(k // 300)
    return [[x, y, 0.0], [x + 1.0, y, 0.0], [x, y + 1.0, 0.5]]


def _nff(bad_token: str | None = None) -> str:
    lines = [HEAD, MATTE]
    for k in range(N):
        a, b, c = _tri(k)
        second = " ".join(map(repr, b)) if k != BAD or bad_token is None else f"1 {bad_token} 0"
        lines.append(f"p 3\n{' '.join(map(repr, a))}\n{second}\n{' '.join(map(repr, c))}\n")
    return "".join(lines)


def _line_of_polygon(k: int) -> int:
    return HEAD.count("\n") + 1 + 4 * k + 1  # HEAD's lines, MATTE, then 4 lines per polygon


def test_nff_error_in_the_50000th_polygon_names_its_line():
    with pytest.raises(SceneError) as err:
        load_scene(_nff("x"), kind="nff")
    here = _line_of_polygon(BAD)
    assert str(err.value) == (
        f"line {here + 2}: expected a number (y of vertex 2/3 of 'p 3' at line {here}), got 'x'"
    )


def test_nff_non_finite_number_in_a_run_names_its_line():
    with pytest.raises(SceneError) as err:
        load_scene(_nff("1e999"), kind="nff")
    here = _line_of_polygon(BAD)
    assert str(err.value) == (
        f"line {here + 2}: y of vertex 2/3 of 'p 3' at line {here} must be a finite "
        "number, got '1e999'"
    )


def test_nff_sphere_validation_error_in_a_run_names_line_and_field():
    spheres = "".join(f"s {k} 0 0 {0 if k == BAD else 0.25}\n" for k in range(N))
    with pytest.raises(SceneError) as err:
        load_scene(HEAD + MATTE + spheres, kind="nff")
    line = HEAD.count("\n") + 2 + BAD
    assert str(err.value) == f"line {line} (objects.{BAD}.radius): Input should be greater than 0"


def _doc(objects: list) -> dict:
    return {
        "format": "rayfarm/scene@1",
        "camera": {"eye": [0, 0, -5], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 40},
        "image": {"width": 8, "height": 8},
        "background": [0, 0, 0],
        "ambient": [1, 1, 1],
        "lights": [{"type": "point", "position": [0, 9, -9]}],
        "materials": {"m": {}},
        "objects": objects,
    }


def _polygons() -> list[dict]:
    return [{"type": "polygon", "vertices": _tri(k), "material": "m"} for k in range(N)]


def test_json_error_in_the_50000th_polygon_names_its_field():
    objects = _polygons()
    objects[BAD]["vertices"][1][1] = "x"
    objects[BAD + 1]["vertices"][2] = [1, 2]
    with pytest.raises(SceneError) as err:
        load_scene(json.dumps(_doc(objects)))
    assert err.value.errors == [
        {"loc": f"objects.{BAD}.vertices.1.1", "msg": "expected a number, got 'x'"},
        {
            "loc": f"objects.{BAD + 1}.vertices.2",
            "msg": "expected a list of 3 numbers, got 2 items",
        },
    ]


def test_json_degenerate_50000th_polygon_and_unknown_material():
    objects = _polygons()
    objects[BAD]["vertices"] = [[0, 0, 0], [1, 1, 1], [2, 2, 2]]
    objects[BAD + 2]["material"] = "nope"
    with pytest.raises(SceneError) as err:
        load_scene(json.dumps(_doc(objects)))
    assert err.value.errors == [
        {"loc": f"objects.{BAD + 2}.material", "msg": "unknown material 'nope' (known: m)"},
        {"loc": f"objects.{BAD}.vertices",
         "msg": "polygon is degenerate: zero area (collinear vertices?)"},
    ]  # fmt: skip


def test_table_dumps_as_pydantic_does():
    """The canonical form (the scene's hash) from the table equals the per-object models' dump,
    for every kind, numbers given as ints and floats, and objects pydantic had to validate."""
    import numpy as np

    objects = [
        {"type": "sphere", "center": [0, 1.5, 2], "radius": 1, "material": "m"},
        {"type": "cone", "base": [0, 0, 0], "base_radius": 1, "apex": [0, 2, 0],
         "apex_radius": 0.0, "material": "m"},
        {"type": "polygon", "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
         "material": "m"},
        {"type": "plane", "point": [0, -1, 0], "normal": [0, 1, 0], "material": "m"},
        {"type": "triangles", "vertices": [[0, 0, 1], [1, 0, 1], [0, 1, 1]], "faces": [[0, 1, 2]],
         "material": "m"},
        {"type": "sphere", "center": (np.float64(3.0), 0, 0), "radius": 0.5, "material": "m"},
    ]  # fmt: skip
    scene = load_scene(_doc(objects))
    models = TypeAdapter(list[Object]).validate_python(objects)
    expected = TypeAdapter(list[Object]).dump_python(models, mode="json")
    assert json.loads(canonical_json(scene))["objects"] == expected
    assert list(scene.objects) == models
    assert [o.type for o in scene.objects] == [o["type"] for o in objects]


def test_json_duplicate_key_deep_in_the_objects_is_named():
    """The decoder's object hook builds each dict at C speed and walks only an object whose
    keys repeat: the first key that repeats is named, as before."""
    doc = json.loads(load_scene_doc_json())
    text = json.dumps(doc)
    spheres = ['{"type": "sphere", "center": [0, 0, 5], "radius": 1, "material": "m"}'] * N
    spheres[BAD] = ('{"type": "sphere", "center": [0, 0, 5], "material": "m", "radius": 1, '
                    '"center": [1, 1, 1], "material": "n"}')  # fmt: skip
    text = text.replace('"objects": []', '"objects": [' + ", ".join(spheres) + "]")
    with pytest.raises(SceneError) as err:
        load_scene(text.encode(), kind="json")  # (a YAML retry of 4 MB would take a minute)
    assert str(err.value) == "document: invalid JSON: duplicate key 'center'"


def load_scene_doc_json() -> str:
    return json.dumps({
        "format": "rayfarm/scene@1",
        "camera": {"eye": [0, 0, -5], "look_at": [0, 0, 0], "up": [0, 1, 0], "fov_y_deg": 40},
        "image": {"width": 8, "height": 8},
        "background": [0, 0, 0], "ambient": [1, 1, 1], "lights": [],
        "materials": {"m": {}}, "objects": [],
    })  # fmt: skip
