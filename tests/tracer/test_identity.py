"""A scene's canonical JSON and hash (tracer/identity.py) are written from the object table's
arrays (issue 13); the bytes must be exactly what ``json.dumps(scene.model_dump(mode="json"),
...)`` wrote before, since stored farm jobs are keyed by the hash."""

from __future__ import annotations

import json
import math
import random
from pathlib import Path

import pytest

from tests.scenes import feature_scene
from tracer.identity import canonical_json, scene_hash
from tracer.loading import load_scene

SPD = Path(__file__).resolve().parents[1] / "data" / "spd"
# scene_hash of each vendored SPD file and of feature_scene(), computed before issue 13's change
# (commit ec0bf88: json.dumps of the whole model_dump)
PINNED = {
    "balls_s2": "6226fa7847e76de45753cb4836522f80a26e87ddcd8261e0af7826d28f35e9e8",
    "gears_s2": "7d851160e6056a5d42c0c58796b22daed36e0cfd5899888821c78df806d54e82",
    "jacks_s1": "4eee7e103b54a5d5185812c55c00e5a7182795b2f109001372f0b8165ae7029f",
    "lattice_s3": "c752212ca8c5a728b116e56680dccaa138a85b2c2cc7322ed9f02cea21fc872f",
    "mount_s3": "2c77f0adc74843d0a878d608df106cc0d3477a91a53aded45b7518e9d2fc439c",
    "rings_s2": "cc8c773ed58bcf92807b7d30b886ee1337ba96c843240f16c5f426a652765ef5",
    "shells_s1": "81205754fb39f5124ae5f643df86ff673b9e94a203cb4a6715a97531e3681b3d",
    "teapot_s2": "0ecce29d88524411b60c8a3dbb4b50c38043b958368fc84e33c1e15142d675cb",
    "tetra_s3": "a81b77b8590052c3f3173ca16e6b5e9796225de67010367650e8846043094ea1",
    "tree_s4": "53386b2020d0c73d89fb9875d852b2b7e8182d5fea2fca6f26a13ec6bdbf62e4",
}
FEATURE_HASH = "b97d765f4d0807b590c97c7476177a745b091a6cd925a9d34c4815bc0303466b"


def reference_json(scene) -> bytes:
    """The definition: the whole document dumped, then json.dumps with sorted keys."""
    return json.dumps(
        scene.model_dump(mode="json"),
        sort_keys=True,
        separators=(",", ":"),
        ensure_ascii=False,
        allow_nan=False,
    ).encode("utf-8")


@pytest.mark.parametrize("name", sorted(PINNED))
def test_spd_scene_hash_is_unchanged(name):
    scene = load_scene(SPD / f"{name}.nff")
    assert canonical_json(scene) == reference_json(scene)
    assert scene_hash(scene) == PINNED[name]


def test_feature_scene_hash_is_unchanged():
    scene = load_scene(feature_scene())
    assert canonical_json(scene) == reference_json(scene)
    assert scene_hash(scene) == FEATURE_HASH


def _number(rng: random.Random, wide: bool = True) -> float | int:
    """Floats whose repr takes every form: -0.0, exponents, 17 digits, small ints (wide: also
    magnitudes from 1e-30 to 1e30)."""
    pick = rng.randrange(8) if wide else rng.randrange(3, 8)
    if pick == 0:
        return rng.choice([0.0, -0.0, 1.0, -1.0, 0.1, 1e-7, 1e16, 1e22, 5e-324])
    if pick == 1:
        return rng.randint(-5, 5)
    if pick == 2:
        return rng.uniform(-1, 1) * 10.0 ** rng.randint(-30, 30)
    if pick == 3:
        return float(f"{rng.uniform(-100, 100):.6g}")
    return rng.uniform(-10, 10)


def _random_scene(seed: int) -> dict:
    rng = random.Random(seed)
    doc = feature_scene()
    names = list(doc["materials"])
    doc["materials"]['naïve "q" \\ ✓'] = {"color": [0.5, 0.5, 0.5]}
    names.append('naïve "q" \\ ✓')
    objs = doc["objects"]
    for _ in range(rng.randint(50, 300)):
        mat = rng.choice(names)
        kind = rng.randrange(4)
        c = [_number(rng, wide=kind == 0) for _ in range(3)]
        if kind == 0:
            objs.append({"type": "sphere", "center": c, "radius": abs(_number(rng)) + 0.5,
                         "material": mat})  # fmt: skip
        elif kind == 1:
            apex = [c[0], c[1] + 1.0 + abs(_number(rng, False)), c[2]]
            objs.append({"type": "cone", "base": c, "base_radius": rng.choice([0, 0.5, 1e-3]),
                         "apex": apex, "apex_radius": 0.25, "material": mat})  # fmt: skip
        else:  # planar polygons of 3 to 6 vertices (a regular polygon in z = c[2])
            m = rng.randint(3, 6)
            r = 1.0 + abs(_number(rng, False))
            turn = [2 * math.pi * k / m for k in range(m)]
            verts = [[c[0] + r * math.cos(t), c[1] + r * math.sin(t), c[2]] for t in turn]
            objs.append({"type": "polygon", "vertices": verts, "material": mat})
    rng.shuffle(objs)
    return doc


@pytest.mark.parametrize("seed", range(6))
def test_random_scene_canonical_json_is_the_dump(seed):
    scene = load_scene(_random_scene(seed))
    assert canonical_json(scene) == reference_json(scene)
    again = load_scene(json.dumps(_random_scene(seed)).encode())
    assert canonical_json(again) == canonical_json(scene)


def test_negative_zero_is_kept_apart_from_zero():
    doc = feature_scene()
    doc["objects"] += [
        {"type": "sphere", "center": [0.0, -0.0, 0.0], "radius": 1.0, "material": "red"},
        {"type": "sphere", "center": [-0.0, 0.0, -0.0], "radius": 1.0, "material": "red"},
    ]
    scene = load_scene(doc)
    text = canonical_json(scene)
    assert text == reference_json(scene)
    assert b'"center":[0.0,-0.0,0.0]' in text and b'"center":[-0.0,0.0,-0.0]' in text
