"""The kernel's depth loop, camera rays and sample offsets (tracer/native/trace.c, camera.c)
against their numpy definitions (whitted.trace_arrays, Camera.directions, sampling's
*_arrays): equal bit for bit, with the same ray counts, on scenes of every primitive kind and
material (mirrors, glass with total internal reflection, checkers, smooth triangles, float64
triangles), at depths and weight cut-offs that prune rays."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_hits import random_doc

from scenes import extent_scene, feature_scene
from tracer import sampling
from tracer.loading import load_scene
from tracer.whitted import new_stats, trace, trace_arrays, trace_camera
from tracer.world import World


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _glassy(doc: dict) -> dict:
    """random_doc with glass, mirror and checker materials spread over its objects."""
    doc["materials"] = {
        "m": {"color": [0.7, 0.6, 0.5], "ka": 0.1, "kd": 0.6, "ks": 0.3, "shininess": 30,
              "checker": {"color": [0.1, 0.2, 0.3], "size": 0.37}},
        "glass": {"color": [1, 1, 1], "kd": 0.05, "ks": 0.5, "shininess": 120, "kr": 0.2,
                  "kt": 0.8, "ior": 1.7},
        "mirror": {"color": [0.2, 0.2, 0.2], "kd": 0.2, "ks": 0.6, "shininess": 90, "kr": 0.7},
    }  # fmt: skip
    for k, obj in enumerate(doc["objects"]):
        obj["material"] = ("m", "glass", "mirror")[k % 3]
    return doc


DOCS = {
    "features": lambda: feature_scene(40, 30, max_depth=6),
    "random-glass": lambda: _glassy(random_doc(3)),
    "planet": lambda: extent_scene("planet", width=40, height=30),
    "tiny-float64-triangles": lambda: extent_scene("tiny", width=40, height=30),
    "far": lambda: extent_scene("far", width=40, height=30),
}


SPD = Path(__file__).resolve().parents[1] / "data" / "spd"
SPD_SCENES = ("mount_s3", "gears_s2", "teapot_s2", "tree_s4", "shells_s1")  # meshes, 144-gons, ...


@pytest.fixture(scope="module", params=sorted(DOCS) + list(SPD_SCENES))
def world(request) -> World:
    if request.param in SPD_SCENES:
        scene = load_scene(SPD / f"{request.param}.nff").with_image(width=48, height=48)
        return World(scene)
    return World(load_scene(DOCS[request.param]()))


def _camera_samples(world: World, spp: int = 3):
    rows, cols = np.divmod(np.arange(world.width * world.height), world.width)
    sx, sy = sampling.pixel_offsets_arrays(world.seed, spp, rows, cols)
    return rows, cols, sx, sy


@pytest.mark.parametrize("min_weight", [0.0, 0.05])
def test_the_kernels_camera_rays_and_depth_loop_are_the_numpy_ones(world, min_weight):
    rows, cols, sx, sy = _camera_samples(world)
    spp = sx.shape[1]
    dirs = world.camera.directions(np.repeat(rows, spp), np.repeat(cols, spp), sx.ravel(),
                                   sy.ravel())  # fmt: skip
    eye = np.broadcast_to(world.camera.eye, dirs.shape).copy()
    want_stats, got_stats, cam_stats = new_stats(), new_stats(), new_stats()
    want = trace_arrays(world, eye, dirs, want_stats, min_weight)
    got = trace(world, eye, dirs, got_stats, min_weight)
    from_camera = trace_camera(world, rows, cols, sx, sy, cam_stats, min_weight)
    assert _same(got, want) and _same(from_camera, want)
    assert got_stats == want_stats == cam_stats
    assert want_stats["shadow"] > 0
    assert (want_stats["reflected"] > 0) == bool((world.materials.kr > 0).any())


def test_rays_from_anywhere_inside_the_scene_too(world):
    """Rays from random points in all directions (inside objects, grazing, missing)."""
    rng = np.random.default_rng(11)
    o = rng.uniform(-1.2, 1.2, (3000, 3))
    d = rng.normal(size=(3000, 3))
    d /= np.sqrt((d * d).sum(axis=1))[:, None]
    want_stats, got_stats = new_stats(), new_stats()
    want = trace_arrays(world, o, d, want_stats, 0.0)
    assert _same(trace(world, o, d, got_stats), want) and got_stats == want_stats


def test_an_empty_batch():
    world = World(load_scene(feature_scene(8, 6)))
    stats = new_stats()
    assert trace(world, np.zeros((0, 3)), np.zeros((0, 3)), stats).shape == (0, 3)
    assert stats == new_stats()


def test_refraction_counts_and_total_internal_reflection_are_traced():
    world = World(load_scene(_glassy(random_doc(3))))
    rows, cols, sx, sy = _camera_samples(world, 1)
    stats = new_stats()
    trace_camera(world, rows, cols, sx, sy, stats)
    assert stats["refracted"] > 0


@pytest.mark.parametrize("seed", [0, 7, -3, 2**40 + 5])
@pytest.mark.parametrize("spp", [1, 2, 4, 6, 10, 16])
def test_pixel_offsets_are_the_numpy_ones(seed, spp):
    rows = np.repeat(np.arange(0, 300, 37), 9)
    cols = np.tile(np.arange(0, 5000, 601), 9)
    got = sampling.pixel_offsets(seed, spp, rows, cols)
    want = sampling.pixel_offsets_arrays(seed, spp, rows, cols)
    assert _same(got[0], want[0]) and _same(got[1], want[1])


@pytest.mark.parametrize("seed", [0, 5, -1])
@pytest.mark.parametrize(("first", "count"), [(0, 4), (4, 4), (8, 8), (0, 1), (13, 19), (0, 64)])
def test_progressive_offsets_are_the_numpy_ones(seed, first, count):
    rows = np.arange(0, 90, 7)
    cols = np.arange(3, 3 + 13 * 11, 11)
    got = sampling.progressive_offsets(seed, rows, cols, first, count)
    want = sampling.progressive_offsets_arrays(seed, rows, cols, first, count)
    assert _same(got[0], want[0]) and _same(got[1], want[1])
