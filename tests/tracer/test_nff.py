"""NFF (SPD's format) → scene-v1: the grammar, the README's mapping, errors, SPD files, convert."""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml

from tracer.cli import cmd_convert
from tracer.loaders.convert import nff_to_scene, scene_to_nff
from tracer.loaders.nff import looks_like_nff, parse_nff
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.scene import SceneError
from tracer.world import World

# SPD's small sizes, one file per generator, vendored (public domain: tests/data/README.md)
SPD = Path(__file__).resolve().parents[1] / "data" / "spd"

VIEW = """v
from 0 -5 1
at 0 0 0.5
up 0 0 1
angle 40
hither 0.01
resolution 32 24
"""
MATTE = "f 1 0.5 0.25 0.8 0 100000 0 1\n"


def nff(body: str, view: str = VIEW) -> dict:
    return parse_nff(view + body)


def error_of(text: str) -> dict:
    with pytest.raises(SceneError) as info:
        parse_nff(text)
    assert len(info.value.errors) == 1
    return info.value.errors[0]


# -- grammar -------------------------------------------------------------------------------------
def test_viewpoint_and_defaults():
    doc = nff(MATTE + "s 0 0 0 1\n")
    assert doc["format"] == "rayfarm/scene@1"
    assert doc["camera"] == {
        "eye": [0.0, -5.0, 1.0],
        "look_at": [0.0, 0.0, 0.5],
        "up": [0.0, 0.0, 1.0],
        "fov_y_deg": 40.0,
    }
    assert doc["image"] == {"width": 32, "height": 24, "spp": 1, "max_depth": 5, "seed": 0}
    assert doc["background"] == [0.0, 0.0, 0.0]  # no 'b'
    assert doc["ambient"] == [1.0, 1.0, 1.0]
    assert doc["lights"] == []
    assert doc["objects"] == [
        {"type": "sphere", "center": [0.0, 0.0, 0.0], "radius": 1.0, "material": "m0"}
    ]
    load_scene(doc)


def test_comments_anywhere_and_background_before_v():
    text = (
        "# a header comment\n"
        "b 0.1 0.2 0.3   # background first\n"
        "v # the view\n"
        "from 0 -5 1 # eye\n"
        "at 0 0 # look_at continues\n 0.5\n"
        "up 0 0 1\nangle 40\nhither 0.01\nresolution 32 24\n"
        "#f 9 9 9 9 9 9 9 9 (commented out)\n"
        + MATTE
        + "s 0 0 0#radius next\n 1\n# trailing comment without newline"
    )
    doc = parse_nff(text)
    assert doc["background"] == [0.1, 0.2, 0.3]
    assert doc["camera"]["look_at"] == [0.0, 0.0, 0.5]
    assert len(doc["materials"]) == 1
    assert doc["objects"][0]["radius"] == 1.0


def test_cone_on_one_line_or_spread_over_lines():
    one = nff(MATTE + "c 0 0 0 0.5 0 0 2 0.25\n")
    spread = nff(MATTE + "c\n0 0 0 0.5\n0 0 2\n0.25\n")
    expected = {
        "type": "cone",
        "base": [0.0, 0.0, 0.0],
        "base_radius": 0.5,
        "apex": [0.0, 0.0, 2.0],
        "apex_radius": 0.25,
        "material": "m0",
    }
    assert one["objects"] == spread["objects"] == [expected]


def test_polygons_stay_polygons():
    doc = nff(MATTE + "p 3\n0 0 0\n1 0 0\n0 1 0\np 3 0 0 1 1 0 1 0 1 1\n")
    assert [o["type"] for o in doc["objects"]] == ["polygon", "polygon"]
    assert doc["objects"][1]["vertices"] == [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]
    # a concave polygon (an L) is kept whole for the crossing test
    doc = nff(MATTE + "p 6\n0 0 0\n2 0 0\n2 1 0\n1 1 0\n1 2 0\n0 2 0\n")
    assert len(doc["objects"][0]["vertices"]) == 6
    load_scene(doc)


def test_pp_runs_become_one_triangles_object_with_normals():
    fan = (
        "pp 3\n0 0 0 0 0 1\n1 0 0 0 0 1\n1 1 0 0 0.1 1\n"
        "pp 3\n0 0 0 0 0 1\n1 1 0 0 0.1 1\n0 1 0 0 0 1\n"
        "pp 3 0 1 0 0 0 1  1 1 0 0 0.1 1  0 2 0 1 0 1\n"
    )
    other = "f 0 0 1 0.5 0.5 20 0 1\n"
    doc = nff(MATTE + fan + other + fan + MATTE + fan)
    objs = doc["objects"]
    assert [o["type"] for o in objs] == ["triangles"] * 3
    assert [o["material"] for o in objs] == ["m0", "m1", "m0"]
    tri = objs[0]
    # identical (vertex, normal) pairs are shared, in order of first appearance
    assert tri["vertices"] == [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 2, 0]]
    assert tri["normals"] == [[0, 0, 1], [0, 0, 1], [0, 0.1, 1], [0, 0, 1], [1, 0, 1]]
    assert tri["faces"] == [[0, 1, 2], [0, 2, 3], [3, 2, 4]]
    assert objs[1] == objs[2] | {"material": "m1"}
    # a vertex met with another normal is a vertex of its own
    doc = nff(MATTE + "pp 3 0 0 0 0 0 1 1 0 0 0 0 1 0 1 0 0 0 1\n"
              "pp 3 0 0 0 1 0 0 0 1 0 0 0 1 1 1 0 0 0 1\n")  # fmt: skip
    assert len(doc["objects"][0]["vertices"]) == 5
    load_scene(doc)


def test_pp_run_breaks_at_other_objects_and_fans_bigger_polygons():
    doc = nff(
        MATTE + "pp 3 0 0 0 0 0 1 1 0 0 0 0 1 0 1 0 0 0 1\n"
        "s 5 5 5 1\n"
        "pp 4 0 0 0 0 0 1 1 0 0 0 0 1 1 1 0 0 0 1 0 1 0 0 0 1\n"
    )
    assert [o["type"] for o in doc["objects"]] == ["triangles", "sphere", "triangles"]
    assert doc["objects"][2]["faces"] == [[0, 1, 2], [0, 2, 3]]


def test_lights_with_and_without_colour():
    doc = nff("l 1 2 3\nl 4 5 6 0.5 0.25 1\nl 7 8 9\n" + MATTE + "s 0 0 0 1\n")
    third = 1 / math.sqrt(3)  # N = 3 lights in the file, coloured ones included
    assert doc["lights"] == [
        {"type": "point", "position": [1.0, 2.0, 3.0], "color": [third] * 3},
        {"type": "point", "position": [4.0, 5.0, 6.0], "color": [0.5, 0.25, 1.0]},
        {"type": "point", "position": [7.0, 8.0, 9.0], "color": [third] * 3},
    ]
    single = nff("l 1 2 3\n" + MATTE + "s 0 0 0 1\n")
    assert single["lights"][0]["color"] == [1.0, 1.0, 1.0]
    # a light before 'v' and after the objects counts too
    late = parse_nff("l 0 0 9\n" + VIEW + MATTE + "s 0 0 0 1\nl 9 0 0\nl 0 9 0\nl 9 9 9\n")
    assert [lt["color"] for lt in late["lights"]] == [[0.5] * 3] * 4


def test_f_mapping():
    doc = nff(
        "f 1 0.9 0.7 0.5 0.3 3.0827 0 1\ns 0 0 0 1\n"  # highlight + mirror
        "f 1 1 1 0.8 0.4 100000 0 0\ns 3 0 0 1\n"  # Shine >= 100000: no highlight; ior 0 → 1
        "f 1 1 1 0.1 0.1 101.148 0.9 1.5\ns 6 0 0 1\n"  # glass
        "f 1 1 1 0.1 0.1 101.148 0 1.5\ns 9 0 0 1\n"  # T = 0: ior 1
    )
    m = doc["materials"]
    base = {"ka": 0.1}
    assert m["m0"] == base | {
        "color": [1.0, 0.9, 0.7],
        "kd": 0.5,
        "ks": 0.3,
        "shininess": 3.0827,
        "kr": 0.3,
        "kt": 0.0,
        "ior": 1.0,
    }
    assert m["m1"] == base | {
        "color": [1.0, 1.0, 1.0],
        "kd": 0.8,
        "ks": 0.0,
        "shininess": 100000.0,
        "kr": 0.4,
        "kt": 0.0,
        "ior": 1.0,
    }
    assert m["m2"]["kt"] == 0.9 and m["m2"]["ior"] == 1.5 and m["m2"]["ks"] == 0.1
    assert m["m3"]["kt"] == 0.0 and m["m3"]["ior"] == 1.0
    assert [o["material"] for o in doc["objects"]] == ["m0", "m1", "m2", "m3"]
    load_scene(doc)


def test_identical_f_lines_share_a_material_and_unused_ones_are_dropped():
    doc = nff(
        "f 0 1 0 1 0 100000 0 0\n"  # unused
        + MATTE
        + "s 0 0 0 1\nf 0 0 1 1 0 100000 0 0\ns 1 0 0 1\n"
        + MATTE.replace(" 1\n", " 0\n")  # same material (T = 0: ior is 1 either way)
        + "s 2 0 0 1\n"
    )
    assert list(doc["materials"]) == ["m0", "m1"]
    assert doc["materials"]["m0"]["color"] == [1.0, 0.5, 0.25]
    assert [o["material"] for o in doc["objects"]] == ["m0", "m1", "m0"]


# -- errors --------------------------------------------------------------------------------------
def test_error_bad_number():
    e = error_of(VIEW + MATTE + "s 0 0 abc 1\n")
    assert e["loc"] == "line 9"
    assert "'abc'" in e["msg"] and "'s'" in e["msg"] and "number" in e["msg"]


def test_error_not_finite():
    e = error_of(VIEW + MATTE + "s 0 0 0\ninf\n")
    assert e["loc"] == "line 10" and "finite" in e["msg"] and "'inf'" in e["msg"]


def test_error_unknown_entity():
    e = error_of(VIEW + MATTE + "\n\nt 1 2 3\n")
    assert e["loc"] == "line 11"
    assert "unknown entity 't'" in e["msg"]


def test_error_truncated_polygon():
    e = error_of(VIEW + MATTE + "p 4\n0 0 0\n1 0 0\n1 1 0\ns 0 0 0 1\n")
    assert e["loc"] == "line 13"  # where 's' stands instead of vertex 4
    assert "'s'" in e["msg"] and "vertex 4/4" in e["msg"] and "line 9" in e["msg"]
    assert "cut short" in e["msg"]
    e = error_of(VIEW + MATTE + "pp 3\n0 0 0 0 0 1\n1 0 0 0 0 1\n")
    assert e["loc"] == "line 11" and "end of the file" in e["msg"] and "'pp 3'" in e["msg"]


def test_error_counts():
    assert "at least 3" in error_of(VIEW + MATTE + "p 2\n0 0 0\n1 0 0\n")["msg"]
    e = error_of(VIEW + MATTE + "p four\n")
    assert e["loc"] == "line 9" and "'four'" in e["msg"]
    e = error_of(VIEW + MATTE + "s 0 0 0 1 2\n")  # one number too many
    assert e["loc"] == "line 9" and "unexpected number '2'" in e["msg"]


def test_error_view_and_materials():
    e = error_of("v\nfrom 0 0 5\nat 0 0 0\nangle 45\nresolution 32 24\n" + MATTE)
    assert e["loc"] == "line 1" and "'up'" in e["msg"]
    e = error_of(VIEW.replace("resolution 32 24", "resolution 32 2.5"))
    assert e["loc"] == "line 7" and "height" in e["msg"]
    e = error_of(VIEW + "s 0 0 0 1\n")
    assert e["loc"] == "line 8" and "'f'" in e["msg"]
    with pytest.raises(SceneError, match="no 'v'"):
        parse_nff(MATTE + "s 0 0 0 1\n")
    e = error_of(VIEW + "f 1 1 1 0 0 1 0.5 0\n")
    assert e["loc"] == "line 8" and "refraction" in e["msg"]


def test_validation_errors_name_the_nff_line(tmp_path):
    text = VIEW.replace("up 0 0 1", "up 0 10 -1") + "f 1 1 1 -1 0 100000 0 0\n"
    text += "s 0 0 0 1\np 4\n0 0 0\n1 0 0\n1 1 1\n0 1 0\n"
    with pytest.raises(SceneError) as info:
        load_scene(text)
    locs = {e["loc"] for e in info.value.errors}
    assert "line 4 (camera.up)" in locs
    assert "line 8 (materials.m0.kd)" in locs
    assert "line 10 (objects.1.vertices)" in locs


# -- load_scene wiring ---------------------------------------------------------------------------
def test_load_scene_detects_nff(tmp_path):
    text = "# NFF\n" + VIEW + MATTE + "s 0 0 0 1\n"
    path = tmp_path / "ball.nff"
    path.write_text(text)
    for source in (path, str(path), text, text.encode()):
        scene = load_scene(source)
        assert scene.objects[0].type == "sphere"
    assert load_scene(path).base_dir == tmp_path
    odd = tmp_path / "ball.txt"
    odd.write_text(text)
    assert load_scene(odd, kind="nff").image.width == 32
    assert load_scene(text, kind="nff").image.height == 24
    with pytest.raises(SceneError, match="not found"):
        load_scene(str(tmp_path / "missing.nff"))
    with pytest.raises(SceneError):  # kind wins: NFF is no YAML mapping
        load_scene(text, kind="yaml")
    with pytest.raises(ValueError):
        load_scene(text, kind="obj")


def test_looks_like_nff():
    assert looks_like_nff("v\nfrom 0 0 1")
    assert looks_like_nff("# c\n\n  b 0.1 0.2 0.3\n")
    assert looks_like_nff("pp 3\n")
    assert looks_like_nff("s -1 2 3 4")
    assert not looks_like_nff("v: 1")
    assert not looks_like_nff("s: 1")
    assert not looks_like_nff("v x")
    assert not looks_like_nff('{"format": "rayfarm/scene@1"}')
    assert not looks_like_nff("format: rayfarm/scene@1\ncamera: {}\n")


def test_json_and_yaml_still_load():
    doc = nff(MATTE + "s 0 0 0 1\n")
    assert load_scene(json.dumps(doc)).objects[0].radius == 1.0
    assert load_scene(yaml.safe_dump(doc)).objects[0].radius == 1.0
    assert load_scene(json.dumps(doc).encode(), kind="json").image.width == 32


# -- the SPD files -------------------------------------------------------------------------------
# SPD's README table at its default sizes: spheres, cones/cylinders, polygons, patches (pp
# triangles), lights
README_COUNTS = {
    "balls_s4": (7381, 0, 1, 0, 3),
    "gears_s4": (0, 0, 9345, 0, 5),
    "mount_s6": (4, 0, 8192, 0, 1),
    "rings_s7": (4200, 4200, 1, 0, 3),
    "teapot_s12": (0, 0, 144, 9120, 2),
    "tetra_s6": (0, 0, 4096, 0, 1),
    "tree_s11": (4095, 4095, 1, 0, 7),
}


def spd_counts(generator: str, s: int) -> tuple[int, int, int, int, int]:
    """What SPD's generator writes at size flag s, from its construction: the sphereflake has 9
    children per sphere, s levels deep; tetra splits each tetrahedron into 4, s times (4^s
    triangles); mount subdivides 2 triangles 4-fold s times; the tree has 2^(s+1) - 1 branches,
    each a cone with a sphere at its joint; rings stacks sum(1..s of i^2) rings of 30 spheres and
    30 cylinders; gears is s^3 gears of 146 polygons (two 144-gon faces, 144 side quads) on one
    floor; teapot is 32 Bezier patches of s x s quads, 2 triangles each, less the s degenerate
    triangles of the 8 patches with a collapsed edge (lid tip, bottom centre), on an s x s
    checker floor."""
    rings = s * (s + 1) * (2 * s + 1) // 6
    return {
        "balls": ((9 ** (s + 1) - 1) // 8, 0, 1, 0, 3),
        "gears": (0, 0, 146 * s**3 + 1, 0, 5),
        "mount": (4, 0, 2 * 4**s, 0, 1),
        "rings": (30 * rings, 30 * rings, 1, 0, 3),
        "teapot": (0, 0, s * s, 64 * s * s - 8 * s, 2),
        "tetra": (0, 0, 4**s, 0, 1),
        "tree": (2 ** (s + 1) - 1, 2 ** (s + 1) - 1, 1, 0, 7),
    }[generator]


def split_name(name: str) -> tuple[str, int]:
    generator, size = name.rsplit("_s", 1)
    return generator, int(size)


def counts(doc: dict) -> tuple[int, int, int, int, int]:
    kinds = Counter(o["type"] for o in doc["objects"])
    patches = sum(len(o["faces"]) for o in doc["objects"] if o["type"] == "triangles")
    return (kinds["sphere"], kinds["cone"], kinds["polygon"], patches, len(doc["lights"]))


@pytest.mark.parametrize("name", sorted(README_COUNTS))
def test_spd_construction_gives_the_readme_counts(name):
    """The counts below are SPD's own published ones at its default sizes (the files are too big
    to keep here, 0.3-1.5 MB each): the construction rules reproduce every one of them."""
    assert spd_counts(*split_name(name)) == README_COUNTS[name]


SMALL_SPD = ["balls_s2", "gears_s2", "mount_s3", "rings_s2", "teapot_s2", "tetra_s3", "tree_s4"]


@pytest.mark.parametrize("name", SMALL_SPD)
def test_spd_counts_follow_the_construction(name):
    doc = parse_nff((SPD / f"{name}.nff").read_text())
    generator, s = split_name(name)
    assert counts(doc) == spd_counts(generator, s)
    if generator == "gears":  # two concave 144-gon faces per gear
        sizes = Counter(len(o["vertices"]) for o in doc["objects"])
        assert sizes[144] == 2 * s**3
    if generator == "teapot":
        assert sum(o["type"] == "triangles" for o in doc["objects"]) <= 3  # one per material run


def test_every_generator_has_a_file():
    """SPD's ten generators, each at a small size: the seven classic scenes and jacks, lattice
    and shells."""
    stems = sorted(p.stem for p in SPD.glob("*.nff"))
    assert stems == sorted([*SMALL_SPD, "jacks_s1", "lattice_s3", "shells_s1"])


@pytest.mark.parametrize("path", sorted(SPD.glob("*.nff")), ids=lambda p: p.stem)
def test_every_spd_file_parses_and_round_trips(path):
    doc = parse_nff(path.read_text(), path.name)
    assert doc["image"]["width"] > 0 and doc["objects"]
    again = nff_to_scene(scene_to_nff(doc))
    assert again == doc
    assert json.loads(json.dumps(doc)) == doc  # a plain JSON document


@pytest.mark.parametrize("name", ["balls_s2", "tetra_s3"])
def test_small_spd_scene_loads_and_renders(name):
    scene = load_scene(SPD / f"{name}.nff")
    assert scene.image.width == 512 and scene.image.max_depth == 5
    img = render_image(World(scene.with_image(width=64, height=64)), 32)
    assert img.shape == (64, 64, 3)
    assert np.isfinite(img).all()
    assert img.max() > 0.1  # lit, not all background


# -- scene_to_nff: what NFF cannot express -------------------------------------------------------
def rich_doc() -> dict:
    doc = nff("b 0.1 0.1 0.1\nl 1 2 3\nl 4 5 6 0.5 0.5 0.5\n" + MATTE + "s 0 0 0 1\n")
    doc["image"]["spp"] = 4
    doc["ambient"] = [0.5, 0.5, 0.5]
    doc["materials"]["chk"] = {
        "color": [1, 1, 1],
        "ka": 0.2,
        "ks": 0.5,
        "kr": 0.2,
        "checker": {"color": [0, 0, 0], "size": 1},
    }
    doc["objects"] += [
        {"type": "plane", "point": [0, 0, -1], "normal": [0, 0, 1], "material": "chk"},
        {"type": "polygon", "vertices": [[0, 0, 2], [1, 0, 2], [0, 1, 2]], "material": "chk"},
        {
            "type": "triangles",
            "vertices": [[0, 0, 3], [1, 0, 3], [0, 1, 3]],
            "faces": [[0, 1, 2]],
            "material": "m0",
        },
    ]
    return doc


def test_scene_to_nff_refuses_what_nff_cannot_express():
    with pytest.raises(SceneError) as info:
        scene_to_nff(rich_doc())
    locs = {e["loc"] for e in info.value.errors}
    assert {
        "image.spp",
        "ambient",
        "objects.1",
        "materials.chk.checker",
        "materials.chk.ka",
        "materials.chk.kr",
    } <= locs
    assert "objects.0" not in locs and "materials.m0.ka" not in locs


def test_scene_to_nff_lossy_skips_with_warnings():
    warnings: list[str] = []
    text = scene_to_nff(rich_doc(), lossy=True, warnings=warnings)
    assert any(w.startswith("objects.1:") and "plane" in w for w in warnings)
    assert any(w.startswith("image.spp:") for w in warnings)
    back = parse_nff(text)
    assert [o["type"] for o in back["objects"]] == ["sphere", "polygon", "polygon"]
    assert back["lights"][1]["color"] == [0.5, 0.5, 0.5]
    assert back["background"] == [0.1, 0.1, 0.1]


def test_scene_to_nff_writes_pp_and_mirror_without_highlight():
    doc = nff(
        "f 0.5 0.5 0.5 0.2 0.7 100000 0 0\n"
        "pp 3 0 0 0 0 0 1 1 0 0 0 0 1 0 1 0 0.1 0 1\n"
        "c 0 0 0 1 0 0 1 1\n"
    )
    text = scene_to_nff(doc)
    assert "pp 3" in text and "f 0.5 0.5 0.5 0.2 0.7 100000 0 1" in text
    assert "resolution 32 24" in text and "angle 40" in text
    assert parse_nff(text) == doc


# -- convert (files and the CLI) -----------------------------------------------------------------
@pytest.mark.parametrize("name", ["teapot_s2", "rings_s2"])
def test_convert_cli_round_trip(tmp_path, name):
    src = SPD / f"{name}.nff"

    def run(a, b, *extra):
        return subprocess.run(
            [sys.executable, "-m", "tracer.cli", "convert", str(a), str(b), *extra],
            capture_output=True,
            text=True,
            timeout=120,
        )

    first, mid, second = tmp_path / "a.json", tmp_path / "b.nff", tmp_path / "c.yaml"
    for a, b in ((src, first), (first, mid), (mid, second)):
        proc = run(a, b)
        assert proc.returncode == 0, proc.stderr
    assert json.loads(first.read_text()) == yaml.safe_load(second.read_text())
    assert json.loads(first.read_text()) == parse_nff(src.read_text())


def test_cmd_convert_errors_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.nff"
    bad.write_text(VIEW + MATTE + "s 0 0 zero 1\n")
    ns = argparse.Namespace(input=str(bad), output=str(tmp_path / "out.json"), lossy=False)
    assert cmd_convert(ns) == 2
    err = capsys.readouterr().err
    assert "line 9" in err and "'zero'" in err and "Traceback" not in err
    # JSON with a plane → NFF: refused, then allowed with --lossy (and a warning)
    doc = rich_doc()
    src = tmp_path / "rich.json"
    src.write_text(json.dumps(doc))
    out = tmp_path / "rich.nff"
    assert cmd_convert(argparse.Namespace(input=str(src), output=str(out), lossy=False)) == 2
    assert "objects.1" in capsys.readouterr().err and not out.exists()
    assert cmd_convert(argparse.Namespace(input=str(src), output=str(out), lossy=True)) == 0
    assert "warning" in capsys.readouterr().err and out.exists()
    wrong = argparse.Namespace(input=str(src), output=str(tmp_path / "x.obj"), lossy=False)
    assert cmd_convert(wrong) == 2
    assert ".nff" in capsys.readouterr().err
