"""`rayfarm render` as a user runs it: a subprocess on a scene file, PNG and EXR out.

Pixels are compared bit for bit: the image depends only on the scene (scene-v1), so the CLI's
process pool must reproduce an in-process `render_image` exactly, whatever the tiling.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenes import feature_scene
from tracer.identity import scene_hash
from tracer.imageio import linear_to_srgb8, read_image
from tracer.loading import load_scene
from tracer.render import render_image
from tracer.whitted import new_stats
from tracer.world import World

SCRIPT = shutil.which("rayfarm", path=str(Path(sys.executable).parent))
RAYFARM = [SCRIPT] if SCRIPT else [sys.executable, "-m", "tracer.cli"]
WIDTH, HEIGHT, DEPTH = 24, 18, 2


def rayfarm(*args) -> subprocess.CompletedProcess:
    return subprocess.run([*RAYFARM, "render", *map(str, args)], capture_output=True, text=True,
                          timeout=120)  # fmt: skip


def reference(scene):
    """render_image of the scene in this process, and its ray counts."""
    stats = new_stats()
    return render_image(World(scene), tile_size=7, stats=stats), stats


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "scene.json"
    path.write_text(json.dumps(feature_scene(WIDTH, HEIGHT, max_depth=DEPTH)))
    return path


@pytest.fixture(scope="module")
def outputs(scene_file):
    """One EXR (quiet, one process) and one PNG (progress bar, a worker per core) by the CLI."""
    exr, png = scene_file.with_name("out.exr"), scene_file.parent / "sub" / "out.png"
    for args in ((scene_file, "-o", exr, "--quiet", "--workers", 1), (scene_file, "-o", png)):
        res = rayfarm(*args)
        assert res.returncode == 0, res.stderr
    return read_image(exr), read_image(png)


def test_exr_is_render_image_bit_for_bit_and_png_its_srgb(scene_file, outputs):
    (exr, _), (png, _) = outputs
    expected, _ = reference(load_scene(scene_file))
    assert exr.dtype == np.float32 and exr.shape == (HEIGHT, WIDTH, 3)
    np.testing.assert_array_equal(exr, expected)
    assert png.dtype == np.uint8
    np.testing.assert_array_equal(png, linear_to_srgb8(exr))
    # by hand: 255·(1.055·0.05^(1/2.4) − 0.055) = 63.2, and 89.0 for 0.1 (the background)
    np.testing.assert_array_equal(png[0, 0], [63, 63, 89])


def test_exr_metadata(scene_file, outputs):
    (_, attrs), _ = outputs
    scene = load_scene(scene_file)
    _, stats = reference(scene)
    assert attrs["rayfarm:scene_hash"] == scene_hash(scene)
    assert (attrs["rayfarm:spp"], attrs["rayfarm:max_depth"]) == (1, DEPTH)
    assert attrs["rayfarm:rays_eye"] == WIDTH * HEIGHT
    for kind in ("shadow", "reflected", "refracted"):
        assert attrs[f"rayfarm:rays_{kind}"] == stats[kind] > 0, kind
    assert attrs["rayfarm:render_seconds"] > 0


def test_overrides_are_honoured(scene_file, tmp_path):
    out = tmp_path / "small.exr"
    res = rayfarm(scene_file, "-o", out, "--quiet", "--width", 20, "--height", 10, "--spp", 2,
                  "--max-depth", 1, "--workers", 1)  # fmt: skip
    assert res.returncode == 0, res.stderr
    pixels, attrs = read_image(out)
    scene = load_scene(scene_file).with_image(width=20, height=10, spp=2, max_depth=1)
    expected, stats = reference(scene)
    np.testing.assert_array_equal(pixels, expected)
    assert attrs["rayfarm:scene_hash"] == scene_hash(scene) != scene_hash(load_scene(scene_file))
    assert (attrs["rayfarm:spp"], attrs["rayfarm:max_depth"]) == (2, 1)
    assert attrs["rayfarm:rays_eye"] == 20 * 10 * 2
    assert attrs["rayfarm:rays_reflected"] == stats["reflected"]


def test_tiles_and_workers_do_not_change_a_bit(scene_file, outputs, tmp_path):
    """24x18 in 5-pixel tiles over 2 processes against one 32-pixel tile in one process."""
    out = tmp_path / "tiled.exr"
    res = rayfarm(scene_file, "-o", out, "--quiet", "--tile-size", 5, "--workers", 2)
    assert res.returncode == 0, res.stderr
    (exr, attrs), _ = outputs
    tiled, tiled_attrs = read_image(out)
    np.testing.assert_array_equal(tiled, exr)
    assert tiled_attrs["rayfarm:rays_shadow"] == attrs["rayfarm:rays_shadow"]


def _unknown_key(doc):
    doc["objects"][1]["radus"] = 2


def _missing_material(doc):
    doc["objects"][0]["material"] = "nope"


BROKEN = {
    "unknown key": (lambda: json.dumps(_edit(_unknown_key)), "objects.1.radus"),
    "missing material": (lambda: json.dumps(_edit(_missing_material)), "objects.0.material"),
    "NaN": (lambda: json.dumps(feature_scene()).replace('"radius": 1,', '"radius": NaN,', 1),
            "objects.1.radius"),
    "broken JSON": (lambda: json.dumps(feature_scene())[:-30], "invalid JSON at line 1"),
}  # fmt: skip


def _edit(change):
    doc = feature_scene()
    change(doc)
    return doc


@pytest.mark.parametrize("case", list(BROKEN))
def test_malformed_scene_is_reported_without_traceback(case, tmp_path):
    text, where = BROKEN[case]
    scene, out = tmp_path / "bad.json", tmp_path / "bad.exr"
    scene.write_text(text())
    res = rayfarm(scene, "-o", out, "--quiet")
    assert res.returncode != 0
    assert where in res.stderr
    assert "Traceback" not in res.stderr
    assert not out.exists()


def test_jpg_output_is_refused(scene_file, tmp_path):
    out = tmp_path / "image.jpg"
    res = rayfarm(scene_file, "-o", out, "--quiet")
    assert res.returncode != 0
    assert ".png or .exr" in res.stderr and "Traceback" not in res.stderr
    assert not out.exists()


def test_render_picks_bigger_tiles_for_one_sample_per_pixel():
    """The default tile edge: 128 where 64x64 tiles would hold fewer than 16,384 camera rays
    and the image still gives every worker four tiles, else 64 (the image never depends on it:
    tests/tracer/test_images.py)."""
    from tracer.tiles import auto_tile_size

    assert auto_tile_size(512, 512, 1, 2) == 128  # 16 tiles of 16,384 rays
    assert auto_tile_size(512, 512, 4, 2) == 64  # 64x64x4 = 16,384 rays already
    assert auto_tile_size(1280, 1024, 10, 2) == 64
    assert auto_tile_size(256, 256, 1, 2) == 64  # 4 tiles of 128: too few for 2 workers
    assert auto_tile_size(512, 512, 1, 4) == 128 and auto_tile_size(512, 512, 1, 5) == 64
