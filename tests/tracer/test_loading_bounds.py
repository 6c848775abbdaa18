"""Documents that cost more than their size to read are refused at once (issue 12, findings 4 and
9): YAML anchors and aliases (the alias bomb), nesting past MAX_DEPTH (JSON 10^5 deep was a
RecursionError), integers of thousands of digits (Python's int<->str limit), oversized text.

Each case asserts the SceneError and its location; the bombs also bound the memory traced while
loading (tracemalloc), never the time.
"""

from __future__ import annotations

import json
import tracemalloc

import pytest

from scenes import feature_scene
from tracer.loading import MAX_DEPTH, MAX_DOCUMENT_BYTES, MAX_INT_DIGITS, load_scene
from tracer.scene import SceneError


def laughs(levels: int, key: str = "lights") -> bytes:
    """The 'billion laughs': each level a list of 9 aliases of the one before, the last used as
    the scene's `key` (9**levels entries once expanded, from a few hundred bytes)."""
    lines = ['l0: &l0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    lines += [f"l{i}: &l{i} [{','.join([f'*l{i - 1}'] * 9)}]" for i in range(1, levels)]
    return ("\n".join(lines) + f"\n{key}: *l{levels - 1}\n").encode()


def peak_bytes(fn) -> int:
    tracemalloc.start()
    try:
        fn()
    finally:
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    return peak


def refused(data: bytes | str, kind: str | None = None) -> SceneError:
    with pytest.raises(SceneError) as info:
        load_scene(data, kind=kind)
    return info.value


# -- YAML anchors and aliases ------------------------------------------------------------------
@pytest.mark.parametrize(
    "data",
    [
        laughs(9),  # 820 bytes in the audit: 11 s and 766 MB of the API
        laughs(7, "objects"),
        b"base: &b {radius: 1}\nobjects:\n  - <<: *b\n    type: sphere\n",  # a merge key
        b"format: &f rayfarm/scene@1\n",  # an anchor alone
    ],
)
def test_yaml_anchors_and_aliases_are_refused(data):
    errors = []
    peak = peak_bytes(lambda: errors.append(refused(data, "yaml")))
    [error] = errors
    assert len(error.errors) == 1
    assert error.errors[0]["loc"] == "document"
    assert "anchors and aliases (& and *) are not allowed" in error.errors[0]["msg"]
    assert "at line " in error.errors[0]["msg"]
    assert peak < 4 << 20, peak  # the document is a few hundred bytes


def test_yaml_without_aliases_still_loads():
    doc = feature_scene(8, 8)
    text = json.dumps(doc)  # JSON is YAML: flow style, no anchors
    assert load_scene(text.encode(), kind="yaml") == load_scene(doc)


# -- nesting -----------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("data", "kind"),
    [
        (b"[" * 100_000 + b"]" * 100_000, "json"),
        (b"[" * 100_000 + b"]" * 100_000, None),
        (b'{"a":' * 100_000 + b"1" + b"}" * 100_000, "json"),
        (b"[" * (MAX_DEPTH + 1) + b"]" * (MAX_DEPTH + 1), "json"),  # under Python's own limit
        (b"[" * 100_000 + b"]" * 100_000, "yaml"),
        ("".join("  " * i + "a:\n" for i in range(MAX_DEPTH + 2)).encode(), "yaml"),
    ],
)
def test_deep_nesting_is_refused(data, kind):
    error = refused(data, kind)
    assert f"nested more than {MAX_DEPTH} levels deep" in str(error)


def test_nesting_is_located_at_its_field():
    doc = feature_scene(8, 8)
    deep: list = []
    for _ in range(MAX_DEPTH):
        deep = [deep]
    doc["objects"][0]["center"] = deep
    error = refused(json.dumps(doc), "json")
    assert error.errors[0]["loc"].startswith("objects.0.center.0.0.0")


# -- integers ----------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", ["json", "yaml", None])
@pytest.mark.parametrize("digits", [MAX_INT_DIGITS + 1, 5000, 100_000])
def test_huge_integers_are_refused_at_their_field(kind, digits):
    doc = feature_scene(8, 8)
    text = json.dumps(doc).replace('"width": 8', '"width": -' + "9" * digits)
    error = refused(text.encode(), kind)
    assert error.errors == [
        {
            "loc": "image.width",
            "msg": f"an integer of {digits} digits: at most {MAX_INT_DIGITS} are allowed",
        }
    ]


def test_integers_up_to_the_bound_reach_validation():
    doc = feature_scene(8, 8)
    text = json.dumps(doc).replace('"spp": 1', '"spp": ' + "9" * MAX_INT_DIGITS)
    assert load_scene(text, kind="json").image.spp == int("9" * MAX_INT_DIGITS)


# -- size, and NFF -----------------------------------------------------------------------------
def test_an_oversized_document_is_refused_before_parsing():
    error = refused(b" " * (MAX_DOCUMENT_BYTES + 1), "json")
    assert "larger than" in str(error)


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("v\nfrom 1e999 0 0\nat 0 0 0\nup 0 1 0\nangle 40\nhither 1\nresolution 8 8\n", "from"),
        ("v\nfrom 0 0 5\nat 0 0 0\nup 0 1 0\nangle 40\nhither 1\nresolution 8 8\n"
         "p " + "9" * 5000 + "\n0 0 0\n", "vertex count"),
        ("v\nfrom 0 0 5\nat 0 0 0\nup 0 1 0\nangle 40\nhither 1\nresolution 8 8\n"
         "p 99999999999999999999\n0 0 0\n", "line 8"),
        ("s " * 50_000, "line 1"),
    ],
)  # fmt: skip
def test_nff_with_huge_numbers_is_a_scene_error(text, words):
    assert words in str(refused(text, "nff"))
