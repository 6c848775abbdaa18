"""Fuzzing the scene loader and the NFF parser: whatever the bytes, load_scene raises SceneError
or returns a Scene, never another exception (issue 12, finding 9).

A short run in `make test` (RAYFARM_FUZZ_EXAMPLES, default 200 per test); `make fuzz` runs many
more. Inputs are random bytes and text, and documents made of the formats' own tokens, so that
the parsers get past their first line.
"""

from __future__ import annotations

import json
import os

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from scenes import feature_scene
from tracer.loading import load_scene
from tracer.scene import SceneError

EXAMPLES = int(os.environ.get("RAYFARM_FUZZ_EXAMPLES", "200"))
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))

YAML_TOKENS = ["format:", "rayfarm/scene@1", "camera:", "image:", "width:", "objects:", "- ",
               "type: sphere", "&a", "*a", "<<:", "[", "]", "{", "}", ",", ":", "\n", "  ", "!!",
               "!!python/object:os.system", "1e309", "-", "9" * 80, "'", '"', "#", "?", "|", ">",
               "2020-13-45", "0x1f", "0o17", ".inf", ".nan", "~", "null",
               "%YAML 1.1\n---\n"]  # fmt: skip
NFF_TOKENS = ["v", "from", "at", "up", "angle", "hither", "resolution", "b", "l", "f", "c", "s",
              "p", "pp", "0", "1", "-1", "3", "1e999", "nan", "inf", "9" * 30, "0.5", "#", "\n",
              " ", "8"]  # fmt: skip


def loads_or_scene_error(data, kind=None) -> None:
    try:
        load_scene(data, kind=kind)
    except SceneError:
        pass


@FUZZ
@given(st.binary(max_size=2000), st.sampled_from([None, "json", "yaml", "nff"]))
def test_random_bytes(data, kind):
    loads_or_scene_error(data, kind)


@FUZZ
@given(st.lists(st.sampled_from(YAML_TOKENS), max_size=60).map(" ".join))
def test_yaml_made_of_yaml_tokens(text):
    loads_or_scene_error(text.encode(), "yaml")


@FUZZ
@given(st.lists(st.sampled_from(NFF_TOKENS), max_size=80).map(" ".join))
def test_nff_made_of_nff_tokens(text):
    loads_or_scene_error(text, "nff")


def _mutations(base: str):
    """`base` with a few random edits: characters cut, inserted or replaced."""

    @st.composite
    def mutate(draw):
        text = base
        for _ in range(draw(st.integers(1, 4))):
            i = draw(st.integers(0, len(text)))
            junk = draw(st.text(max_size=6) | st.sampled_from(["9" * 70, "[" * 70, "&a", "*a"]))
            cut = draw(st.integers(0, 8))
            text = text[:i] + junk + text[i + cut :]
        return text

    return mutate()


VALID_JSON = json.dumps(feature_scene(8, 8))
VALID_NFF = ("v\nfrom 0 0 5\nat 0 0 0\nup 0 1 0\nangle 40\nhither 1\nresolution 8 8\n"
             "b 0.1 0.1 0.1\nl 1 1 1\nf 1 0 0 0.5 0.5 3 0 1\ns 0 0 0 1\np 3\n0 0 0\n1 0 0\n0 1 0\n"
             "pp 3\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 0 1\nc 0 0 0 1 0 1 0 0.5\n")  # fmt: skip


@FUZZ
@given(_mutations(VALID_JSON), st.sampled_from([None, "json", "yaml"]))
def test_mutated_json_scenes(text, kind):
    loads_or_scene_error(text, kind)


@FUZZ
@given(_mutations(VALID_NFF))
def test_mutated_nff_scenes(text):
    loads_or_scene_error(text, "nff")


def test_the_seeds_of_the_mutations_load():  # else the mutation tests start from an error
    load_scene(VALID_JSON, kind="json")
    load_scene(VALID_NFF, kind="nff")
