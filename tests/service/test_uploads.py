"""The upload rules as pure functions: paths, zips (bombs included), the three body kinds, the
form fields, and full scene validation before anything is queued."""

from __future__ import annotations

import io
import json
import zipfile
from contextlib import contextmanager

import pytest

from scenes import feature_scene
from service.errors import ApiError
from service.submit import check_scene
from service.uploads import (
    ByteCounter,
    Limits,
    Part,
    Upload,
    check_content_length,
    parse_options,
    pick_scene,
    safe_relpath,
    scene_kind,
    unpack_zip,
    upload_from_body,
    upload_from_parts,
)
from tracer.identity import canonical_json, scene_hash
from tracer.loading import load_scene

TRIANGLE_OBJ = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


def zip_of(entries: dict[str, bytes], compression: int = zipfile.ZIP_DEFLATED) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression) as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
    return buf.getvalue()


@contextmanager
def raises(status: int, loc: str | None = None):
    """Expect an ApiError with that status (and an error located at loc)."""
    with pytest.raises(ApiError) as info:
        yield info
    err = info.value
    assert err.status_code == status, err.body()
    if loc is not None:
        assert loc in [e["loc"] for e in err.errors], err.body()


def mesh_doc(path: str = "meshes/tri.obj") -> dict:
    doc = feature_scene(16, 16)
    doc["objects"].append({"type": "mesh", "path": path, "material": "red"})
    return doc


# -- paths -------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("name", "expected"),
    [("a.obj", "a.obj"), ("meshes/a.obj", "meshes/a.obj"), ("./meshes//a.obj", "meshes/a.obj")],
)
def test_safe_relpath_normalises(name, expected):
    assert safe_relpath(name, "x") == expected


@pytest.mark.parametrize(
    ("name", "words"),
    [
        ("../evil", ".."),
        ("a/../../evil", ".."),
        ("/etc/passwd", "absolute"),
        ("C:/evil", "absolute"),
        ("a\\b", "backslash"),
        ("", "empty"),
        ("a\x00b", "NUL"),
        ("./", "bad path"),
    ],
)
def test_safe_relpath_refuses(name, words):
    with raises(400, "where") as info:
        safe_relpath(name, "where")
    assert words in info.value.detail


# -- zips --------------------------------------------------------------------------------------
def test_unpack_zip_reads_regular_files_and_skips_folders_and_junk():
    data = zip_of({"s/scene.json": b"{}", "s/meshes/": b"", "s/meshes/a.obj": b"v",
                   "__MACOSX/s/._scene.json": b"junk", "s/.DS_Store": b"junk"})  # fmt: skip
    assert unpack_zip(data, Limits()) == {"s/scene.json": b"{}", "s/meshes/a.obj": b"v"}


@pytest.mark.parametrize(
    ("entries", "status", "loc"),
    [
        ({"../evil": b"x"}, 400, "zip:../evil"),
        ({"/abs": b"x"}, 400, "zip:/abs"),
        ({"a\\b": b"x"}, 400, "zip:a\\b"),
        ({f"{i}.txt": b"" for i in range(11)}, 413, "zip"),
    ],
)
def test_unpack_zip_refuses(entries, status, loc):
    with raises(status, loc):
        unpack_zip(zip_of(entries), Limits(max_zip_entries=10))


def test_unpack_zip_refuses_symlinks():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        info = zipfile.ZipInfo("link.obj")
        info.external_attr = 0o120777 << 16
        zf.writestr(info, "/etc/passwd")
    with raises(400, "zip:link.obj") as info:
        unpack_zip(buf.getvalue(), Limits())
    assert "symbolic link" in info.value.detail


def test_unpack_zip_stops_a_zip_bomb_at_the_unpacked_limit():
    """300 MB of zeros deflate to ~300 KB; reading stops once the default 256 MiB are passed."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("scene.json", b"{}")
        with zf.open("zeros.bin", "w", force_zip64=True) as f:
            chunk = bytes(1 << 20)
            for _ in range(300):
                f.write(chunk)
    data = buf.getvalue()
    assert len(data) < 1 << 20
    with raises(413, "zip:zeros.bin") as info:
        unpack_zip(data, Limits())
    assert "268,435,456" in info.value.detail


def test_unpack_zip_does_not_trust_declared_sizes():
    """An entry whose headers claim 10 bytes but that inflates to 1 MB is refused, not read."""
    payload = bytes(1 << 20)
    data = bytearray(zip_of({"a.bin": payload}))
    for sig, offset in ((b"PK\x03\x04", 22), (b"PK\x01\x02", 24)):  # uncompressed size fields
        at = data.index(sig)
        data[at + offset : at + offset + 4] = (10).to_bytes(4, "little")
    with raises(400, "zip:a.bin"):
        unpack_zip(bytes(data), Limits())


def test_unpack_zip_refuses_garbage():
    with raises(400, "zip"):
        unpack_zip(b"PK\x03\x04 not really", Limits())


def test_pick_scene_takes_the_shallowest_document_and_its_folder():
    up = pick_scene({"s/scene.yaml": b"a", "s/meshes/a.obj": b"v", "s/extra/notes.json": b"{}",
                     "other/b.obj": b"w"})  # fmt: skip
    assert up.doc == b"a" and up.doc_name == "s/scene.yaml" and up.kind == "yaml"
    assert up.assets == {"meshes/a.obj": b"v", "extra/notes.json": b"{}"}


def test_pick_scene_errors():
    with raises(422, "zip") as info:
        pick_scene({"a.json": b"{}", "b.yml": b"{}"})
    assert "ambiguous" in info.value.detail and "a.json" in info.value.detail
    with raises(422, "zip"):
        pick_scene({"a.obj": b"v"})
    up = pick_scene({"s/scene.nff": b"v", "s/notes.txt": b"x"})  # NFF is a scene document too
    assert (up.doc_name, up.kind, up.assets) == ("s/scene.nff", "nff", {"notes.txt": b"x"})


# -- bodies and parts --------------------------------------------------------------------------
def test_scene_kind():
    assert scene_kind("s.json", None, b"{") == "document"
    assert scene_kind("s.YML", None, b"a") == "document"
    assert scene_kind("s.zip", None, b"PK") == "zip"
    assert scene_kind(None, "application/zip", b"") == "zip"
    assert scene_kind("blob", None, b"PK\x03\x04") == "zip"
    assert scene_kind(None, None, b"{") == "document"
    assert scene_kind("s.nff", None, b"v") == "document"
    with raises(415, "scene") as info:
        scene_kind("s.pov", None, b"#")
    assert "unsupported scene format" in info.value.detail


def test_upload_from_body():
    up = upload_from_body("application/json; charset=utf-8", b"{}", Limits())
    assert (up.doc, up.kind, up.assets) == (b"{}", "json", {})
    assert upload_from_body("application/x-yaml", b"a: 1", Limits()).kind == "yaml"
    up = upload_from_body("application/zip", zip_of({"s.json": b"{}", "m/a.obj": b"v"}), Limits())
    assert up.doc_name == "s.json" and up.assets == {"m/a.obj": b"v"}
    with raises(415, "scene"):
        upload_from_body("text/plain", b"{}", Limits())
    with raises(415, "scene"):
        upload_from_body(None, b"{}", Limits())


def test_upload_from_parts():
    parts = [Part("scene", b"{}", "scene.json", "application/json"),
             Part("assets", b"v", "meshes/a.obj"), Part("tile_size", b"32")]  # fmt: skip
    up, fields = upload_from_parts(parts, Limits())
    assert up.doc_name == "scene.json" and up.kind == "json"
    assert up.assets == {"meshes/a.obj": b"v"} and fields == {"tile_size": "32"}
    # a zip as the scene part, with one more asset beside it
    bundle = zip_of({"s.yaml": b"a", "m/a.obj": b"v"})
    up, _ = upload_from_parts([Part("scene", bundle, "b.zip"), Part("assets", b"w", "m/b.obj")],
                              Limits())  # fmt: skip
    assert up.doc_name == "s.yaml" and up.assets == {"m/a.obj": b"v", "m/b.obj": b"w"}


@pytest.mark.parametrize(
    ("parts", "status", "loc"),
    [
        ([Part("assets", b"v", "a.obj")], 422, "scene"),
        ([Part("scene", b"{}", "a.json"), Part("scene", b"{}", "b.json")], 422, "scene"),
        ([Part("scene", b"{}", "a.json"), Part("assets", b"v")], 422, "assets"),
        ([Part("scene", b"{}", "a.json"), Part("assets", b"v", "../a.obj")], 400,
         "assets:../a.obj"),
        ([Part("scene", b"{}", "a.json"), Part("assets", b"v", "a.obj"),
          Part("assets", b"w", "./a.obj")], 422, "assets:a.obj"),
        ([Part("scene", b"{}", "a.json"), Part("colour", b"red")], 422, "colour"),
        ([Part("scene", b"#", "a.pov")], 415, "scene"),
        ([Part("scene", zip_of({"s.json": b"{}", "a.obj": b"v"}), "s.zip"),
          Part("assets", b"w", "a.obj")], 422, "assets:a.obj"),
    ],
)  # fmt: skip
def test_upload_from_parts_refuses(parts, status, loc):
    with raises(status, loc):
        upload_from_parts(parts, Limits())


# -- sizes and fields --------------------------------------------------------------------------
def test_size_limits():
    check_content_length(None, 10)
    check_content_length("10", 10)
    with raises(413, "body"):
        check_content_length("11", 10)
    with raises(400):
        check_content_length("ten", 10)
    counter = ByteCounter(10)
    counter.add(6)
    with raises(413, "body"):
        counter.add(5)


@pytest.mark.parametrize(
    ("fields", "loc"),
    [
        ({"tile_size": "0"}, "tile_size"),
        ({"tile_size": "1025"}, "tile_size"),
        ({"tile_size": "1.5"}, "tile_size"),
        ({"priority": "1001"}, "priority"),
        ({"priority": "high"}, "priority"),
        ({"name": "x" * 201}, "name"),
    ],
)
def test_parse_options_refuses(fields, loc):
    with raises(422, loc):
        parse_options(fields, 64)


def test_parse_options():
    assert parse_options({}, 64) == parse_options({"tile_size": None, "name": ""}, 64)
    opts = parse_options({"tile_size": "1024", "priority": "-1000", "name": "  hi "}, 64)
    assert (opts.tile_size, opts.priority, opts.name) == (1024, -1000, "hi")
    assert parse_options({"priority": 7}, 64).priority == 7


# -- validation --------------------------------------------------------------------------------
def test_check_scene_accepts_a_scene_with_a_mesh(tmp_path):
    doc = mesh_doc()
    up = Upload(json.dumps(doc).encode(), "s.json",
                {"meshes/tri.obj": TRIANGLE_OBJ, "unused.txt": b"x"}, "json")  # fmt: skip
    checked = check_scene(up, tmp_path)
    (tmp_path / "ref" / "meshes").mkdir(parents=True)
    (tmp_path / "ref" / "meshes" / "tri.obj").write_bytes(TRIANGLE_OBJ)
    scene = load_scene(doc, base_dir=tmp_path / "ref")
    assert checked.hash == scene_hash(scene)
    assert checked.doc_json == canonical_json(scene).decode()
    assert checked.assets == {"meshes/tri.obj": TRIANGLE_OBJ}  # only what the scene reads


def test_check_scene_names_a_mesh_that_was_not_uploaded(tmp_path):
    up = Upload(json.dumps(mesh_doc()).encode(), "s.json", {"other.obj": TRIANGLE_OBJ}, "json")
    with raises(422, "objects.6.path") as info:
        check_scene(up, tmp_path)
    assert "'meshes/tri.obj' is referenced but was not uploaded" in info.value.errors[0]["msg"]


def test_check_scene_reports_a_broken_mesh(tmp_path):
    up = Upload(json.dumps(mesh_doc()).encode(), "s.json", {"meshes/tri.obj": b"garbage"})
    with raises(422):
        check_scene(up, tmp_path)


@pytest.mark.parametrize(
    ("body", "kind", "loc", "words"),
    [
        (b'{"format": "rayfarm/scene@1",\n "camera": }', "json", "s.json", "line 2"),
        (b"format: [\n", "yaml", "s.json", "invalid YAML"),
        (json.dumps({**feature_scene(8, 8), "colour": 1}).encode(), "json", "colour",
         "unknown key"),
        (json.dumps(feature_scene(8, 8)).replace('"radius": 1,', '"radius": NaN,').encode(),
         "json", "objects.1.radius", "finite"),
    ],
)  # fmt: skip
def test_check_scene_reports_scene_errors_with_their_location(tmp_path, body, kind, loc, words):
    with raises(422, loc) as info:
        check_scene(Upload(body, "s.json", {}, kind), tmp_path)
    assert words in info.value.detail


def test_check_scene_refuses_a_gltf_that_reads_outside_the_upload(tmp_path):
    gltf = json.dumps({"asset": {"version": "2.0"}, "buffers": [{"uri": "../../secret.bin"}]})
    up = Upload(json.dumps(mesh_doc("m/a.gltf")).encode(), "s.json", {"m/a.gltf": gltf.encode()})
    with raises(422, "objects.6.path") as info:
        check_scene(up, tmp_path)
    assert "outside the upload" in info.value.detail


def test_check_scene_reads_the_meshes_but_builds_no_world(tmp_path, monkeypatch):
    """Issue 13: the API built the whole World (merged vertices, normals, the BVH) of every
    upload to prove it traceable: a 1 M-triangle mesh cost it 2.2 s and 900 MiB. It now reads
    and checks the mesh files only; the workers build the World."""

    def no_world(*_args, **_kwargs):
        raise AssertionError("the API built a World")

    monkeypatch.setattr("tracer.world.World.__init__", no_world)
    monkeypatch.setattr("tracer.native.hits.NativeHits.__init__", no_world)
    up = Upload(json.dumps(mesh_doc()).encode(), "s.json", {"meshes/tri.obj": TRIANGLE_OBJ})
    assert check_scene(up, tmp_path).assets == {"meshes/tri.obj": TRIANGLE_OBJ}
    # and a mesh the World could not read is refused, at the mesh's path
    bad = TRIANGLE_OBJ.replace(b"f 1 2 3", b"f 1 2 9")
    up = Upload(json.dumps(mesh_doc()).encode(), "s.json", {"meshes/tri.obj": bad})
    with raises(422, "objects.6.path") as info:
        (tmp_path / "2").mkdir()
        check_scene(up, tmp_path / "2")
    assert "meshes/tri.obj" in info.value.errors[0]["msg"]
