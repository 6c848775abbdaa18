"""Uploads through the real API: multipart and zip with a mesh, YAML, NFF; and every kind of bad
upload refused with nothing queued (the server and helpers: conftest.py, api_client.py)."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
from api_client import (
    CUBE_OBJ,
    DEADLINE_S,
    UPLOAD_LIMIT,
    decode_image,
    mesh_scene,
    reference,
    submit,
    wait_status,
    zip_of,
)

from scenes import feature_scene


# -- uploads with files ------------------------------------------------------------------------
def test_multipart_and_zip_uploads_with_a_mesh(api, tmp_path, start_worker):
    doc = mesh_scene()
    scene_json = json.dumps(doc).encode()
    files = [("scene", ("scene.json", scene_json, "application/json")),
             ("assets", ("meshes/cube.obj", CUBE_OBJ, "application/octet-stream"))]  # fmt: skip
    r = api.post("/api/v1/jobs", files=files, data={"tile_size": "8", "name": "cube"})
    assert r.status_code == 201, r.text
    job = r.json()
    assert job["name"] == "cube" and job["tile_size"] == 8 and job["tiles_total"] == 12

    bundle = zip_of({"cube/scene.json": scene_json, "cube/meshes/cube.obj": CUBE_OBJ,
                     "cube/notes.txt": b"unused"})  # fmt: skip
    r = api.post("/api/v1/jobs", content=bundle, headers={"content-type": "application/zip"})
    assert r.status_code == 201, r.text
    zipped = r.json()
    assert zipped["scene"] == job["scene"] and zipped["name"] == "scene"  # same content, same id
    r = api.post("/api/v1/jobs", files={"scene": ("bundle.zip", bundle, "application/zip")})
    assert r.status_code == 201, r.text

    start_worker()
    (tmp_path / "meshes").mkdir()
    (tmp_path / "meshes" / "cube.obj").write_bytes(CUBE_OBJ)
    ref = reference(doc, base_dir=tmp_path)
    for jid in (job["id"], zipped["id"], r.json()["id"]):
        wait_status(api, jid)
        r = api.get(f"/api/v1/jobs/{jid}/image", params={"format": "exr"})
        assert np.array_equal(decode_image(r.content, ".exr"), ref)


def test_yaml_upload(api):
    import yaml

    body = yaml.safe_dump(feature_scene(16, 16)).encode()
    r = api.post("/api/v1/jobs", content=body, headers={"content-type": "application/yaml"})
    assert r.status_code == 201, r.text


# -- bad uploads -------------------------------------------------------------------------------
def _bad_json(text: str):
    return {"content": text.encode(), "headers": {"content-type": "application/json"}}


def _bad_doc(**changes):
    doc = feature_scene(16, 16)
    for path, value in changes.items():
        *parents, leaf = path.split("__")
        node = doc
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node[p]
        node[leaf] = value
    return {"json": doc}


def _zip_body(entries: dict[str, bytes]):
    return {"content": zip_of(entries), "headers": {"content-type": "application/zip"}}


def _symlink_zip():
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("scene.json", json.dumps(feature_scene(16, 16)))
        info = zipfile.ZipInfo("meshes/cube.obj")
        info.external_attr = 0o120777 << 16  # a symlink
        zf.writestr(info, "/etc/passwd")
    return {"content": buf.getvalue(), "headers": {"content-type": "application/zip"}}


def _bomb():
    """A scene plus 64 MB of zeros that deflate to ~64 KB (the unpacked limit is 8 MiB)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("scene.json", json.dumps(feature_scene(16, 16)))
        with zf.open("zeros.bin", "w", force_zip64=True) as f:
            chunk = bytes(1 << 20)
            for _ in range(64):
                f.write(chunk)
    assert len(buf.getvalue()) < UPLOAD_LIMIT
    return {"content": buf.getvalue(), "headers": {"content-type": "application/zip"}}


def _oversized(chunked: bool):
    doc = feature_scene(16, 16)
    doc["objects"] += [{"type": "sphere", "center": [0, 0, -50 - i], "radius": 0.5,
                        "material": "red"} for i in range(40_000)]  # fmt: skip
    body = json.dumps(doc).encode()
    assert len(body) > UPLOAD_LIMIT
    if chunked:  # no Content-Length: the server counts while reading
        return {"content": iter([body[i : i + 65536] for i in range(0, len(body), 65536)]),
                "headers": {"content-type": "application/json"}}  # fmt: skip
    return {"content": body, "headers": {"content-type": "application/json"}}


BAD_UPLOADS = {
    "malformed json": (_bad_json('{"format": "rayfarm/scene@1",\n  "camera": }'), 422,
                       "document", "line 2"),
    "unknown field": (_bad_doc(camera__fovy=40), 422, "camera.fovy", "unknown key"),
    "nan": (_bad_json(json.dumps(feature_scene(16, 16)).replace('"fov_y_deg": 45',
                                                                 '"fov_y_deg": NaN')),
            422, "camera.fov_y_deg", "finite"),
    "missing material": (_bad_doc(objects__1__material="chrome"), 422, "objects.1.material",
                         "unknown material 'chrome'"),
    "zip with ..": (_zip_body({"scene.json": b"{}", "../evil": b"x"}), 400, "zip:../evil", ".."),
    "zip with absolute path": (_zip_body({"scene.json": b"{}", "/etc/evil": b"x"}), 400,
                               "zip:/etc/evil", "absolute"),
    "zip with backslash": (_zip_body({"scene.json": b"{}", "a\\b.obj": b"x"}), 400,
                           "zip:a\\b.obj", "backslash"),
    "zip with symlink": (_symlink_zip(), 400, "zip:meshes/cube.obj", "symbolic link"),
    "zip bomb": (_bomb(), 413, "zip:zeros.bin", "unpacks to more than"),
    "zip with too many entries": (_zip_body({f"f{i}.txt": b"" for i in range(60)}), 413, "zip",
                                  "entries"),
    "zip without a scene": (_zip_body({"a.obj": CUBE_OBJ}), 422, "zip", "no scene document"),
    "zip with two scenes": (_zip_body({"a.json": b"{}", "b.yaml": b"{}"}), 422, "zip",
                            "ambiguous"),
    "not a zip": ({"content": b"PK\x03\x04garbage", "headers": {"content-type":
                                                                "application/zip"}},
                  400, "zip", "zip"),
    "oversized body": (_oversized(chunked=False), 413, "body", "limit"),
    "oversized chunked body": (_oversized(chunked=True), 413, "body", "limit"),
    "mesh not uploaded": ({"files": {"scene": ("s.json", json.dumps(mesh_scene()).encode())}},
                          422, "objects.6.path", "'meshes/cube.obj' is referenced but was not "
                                                 "uploaded"),
    "unknown content type": ({"content": b"hello", "headers": {"content-type": "text/plain"}},
                             415, "scene", "unsupported scene format"),
    "unknown scene suffix": ({"files": {"scene": ("s.pov", b"#include")}}, 415, "scene",
                             "unsupported scene format"),
    "truncated nff": ({"files": {"scene": ("s.nff", b"v\nfrom 0 0 5\n")}}, 422, "line 1",
                      "invalid scene"),
    "asset outside the folder": ({"files": [("scene", ("s.json", b"{}")),
                                            ("assets", ("../x.obj", CUBE_OBJ))]}, 400,
                                 "assets:../x.obj", ".."),
    "missing scene part": ({"files": {"assets": ("a.obj", CUBE_OBJ)}}, 422, "scene", "scene"),
    "unknown part": ({"files": {"scene": ("s.json", b"{}")}, "data": {"tile": "8"}}, 422,
                     "tile", "unknown part"),
    "bad tile size": ({"json": feature_scene(16, 16), "params": {"tile_size": 0}}, 422,
                      "query.tile_size", "greater than or equal to 1"),
    "bad form priority": ({"files": {"scene": ("s.json", json.dumps(feature_scene(8, 8)))},
                           "data": {"priority": "high"}}, 422, "priority", "integer"),
    "not a mapping": (_bad_json("[1, 2, 3]"), 422, "document", "mapping"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(BAD_UPLOADS))
def test_bad_upload_is_refused_and_nothing_is_queued(api, queue, case):
    request, status, loc, words = BAD_UPLOADS[case]
    before = queue.job_ids()
    r = api.post("/api/v1/jobs", **request)
    assert r.status_code == status, r.text
    body = r.json()
    assert words in body["detail"] or any(words in e["msg"] for e in body["errors"]), body
    assert loc in [e["loc"] for e in body["errors"]], body
    assert queue.job_ids() == before == []
    assert queue.queue_depth() == 0
    assert api.get("/healthz").status_code == 200  # still serving
    assert submit(api, feature_scene(8, 8))["status"] == "queued"


NFF = b"""v
from 0 0 5
at 0 0 0
up 0 1 0
angle 40
hither 1
resolution 24 18
b 0.1 0.1 0.2
l 2 3 4
f 0.8 0.3 0.2 0.7 0.3 30 0 0
s 0 0 0 1
"""


def test_nff_upload_renders(api, start_worker):
    """NFF is accepted wherever a scene is (issue 5): read with the README's mapping."""
    r = api.post("/api/v1/jobs", files={"scene": ("ball.nff", NFF)}, data={"tile_size": "8"})
    assert r.status_code == 201, r.text
    job = r.json()
    assert (job["width"], job["height"], job["tiles_total"]) == (24, 18, 9)
    start_worker(max_tiles=9).join(DEADLINE_S)
    assert wait_status(api, job["id"])["status"] == "done"
    exr = api.get(f"/api/v1/jobs/{job['id']}/image", params={"format": "exr"})
    assert exr.status_code == 200
