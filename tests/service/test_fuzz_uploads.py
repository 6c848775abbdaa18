"""Fuzzing the upload parser (service/uploads.py) and the scene check (service/submit.py): any
body, part list, form field or zip gives an Upload or an ApiError (a 4xx), never another
exception (issue 12, finding 9). RAYFARM_FUZZ_EXAMPLES examples per test (200; `make fuzz`: more).
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import zipfile
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scenes import feature_scene
from service.errors import ApiError
from service.submit import check_scene
from service.uploads import (
    JSON_TYPES,
    YAML_TYPES,
    ZIP_TYPES,
    Limits,
    Part,
    Upload,
    parse_options,
    upload_from_body,
    upload_from_parts,
)

EXAMPLES = int(os.environ.get("RAYFARM_FUZZ_EXAMPLES", "200"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
LIMITS = Limits(max_upload_bytes=1 << 16, max_unpacked_bytes=1 << 16, max_zip_entries=8)
TYPES = [*JSON_TYPES, *YAML_TYPES, *ZIP_TYPES, "multipart/form-data", "", "text/plain; x=y"]
TRIANGLE = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"


def mesh_doc() -> dict:
    doc = feature_scene(8, 8)
    doc["objects"].append({"type": "mesh", "path": "m/t.obj", "material": "red"})
    return doc


def zip_bytes(files: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return buf.getvalue()


SEED_ZIP = zip_bytes({"scene.json": json.dumps(mesh_doc()).encode(), "m/t.obj": TRIANGLE})


@st.composite
def mutated(draw, base: bytes):
    data = bytearray(base)
    for _ in range(draw(st.integers(1, 6))):
        i = draw(st.integers(0, len(data)))
        data[i : i + draw(st.integers(0, 4))] = draw(st.binary(max_size=4))
    return bytes(data)


def accepted_or_api_error(fn, *args) -> None:
    try:
        fn(*args)
    except ApiError as exc:
        assert 400 <= exc.status_code < 500, exc.status_code


@FUZZ
@given(st.sampled_from(TYPES), st.binary(max_size=1000) | mutated(SEED_ZIP))
def test_bodies(content_type, body):
    accepted_or_api_error(upload_from_body, content_type, body, LIMITS)


names = st.sampled_from(["scene", "assets", "tile_size", "priority", "name", "x", ""])
filenames = st.none() | st.sampled_from(["s.json", "s.yaml", "s.nff", "s.zip", "a/../b", "/abs",
                                         "a\\b", "m/t.obj", "", "x.txt", "a\x00b"])  # fmt: skip
parts = st.builds(Part, names, st.binary(max_size=300) | mutated(SEED_ZIP), filenames,
                  st.none() | st.sampled_from(TYPES))  # fmt: skip


@FUZZ
@given(st.lists(parts, max_size=6))
def test_multipart_parts(part_list):
    accepted_or_api_error(upload_from_parts, part_list, LIMITS)


field_values = st.none() | st.text(max_size=30) | st.integers() | st.just("9" * 5000)


@FUZZ
@given(st.dictionaries(st.sampled_from(["tile_size", "priority", "name"]), field_values))
def test_form_fields(fields):
    accepted_or_api_error(parse_options, fields, 64)


@FUZZ
@given(mutated(json.dumps(mesh_doc()).encode()), mutated(TRIANGLE),
       st.sampled_from([None, "json", "yaml", "nff"]))  # fmt: skip
def test_scene_checks(doc, mesh, kind):
    with tempfile.TemporaryDirectory() as tmp:
        accepted_or_api_error(check_scene, Upload(doc, "s.json", {"m/t.obj": mesh}, kind),
                              Path(tmp))  # fmt: skip
