"""Speed against accuracy: every knob that trades one for the other, measured against a converged
reference, charted (error against time, log-log, the Pareto front marked) and tabled.

    python bench/accuracy.py [SCENE ...] --out DIR     (= `rayfarm bench accuracy`)

SCENE is a scene file (JSON/YAML) or a built-in name (`glass`, `shapes`); default:
scenes/demo.json glass shapes, at 160x120. For each scene:

- the reference: uniform jittered sampling at --ref-spp (256) samples per pixel, max_depth
  --ref-depth (12), seed 1 (the measured renders use seed 0: independent samples), rendered on
  all cores (its time is not charted);
- `uniform`: the scene-v1 sampler (stratified jitter), spp 1, 2, 4 ... 64, depth = ref depth;
- `sobol`: the adaptive sampler's Owen-scrambled Sobol' points with threshold 0 (every pixel gets
  n samples: uniform sampling with the better point set), n = 2 ... 64;
- `adaptive`: image.adaptive min_spp 4, max_spp 64, thresholds 0.1 ... 0.005;
- `max_depth`: 0 ... 8 at uniform 16 spp;
- `min_weight`: adaptive depth, 0.3 ... 0.001, at uniform 16 spp and the reference's depth;
- `tessellated`: every sphere replaced by an icosphere (trimesh, subdivisions 1 ... 4, 80 to 5,120
  faces, smooth vertex normals), uniform 16 spp, reference depth: what modelling costs;
- `float64 oracle` (scenes it supports: no mesh files): tests/reference_tracer.py, float64
  everywhere, one ray at a time, spp 1, beside the tracer at spp 1. The tracer has no float32
  shading path (it shades in float64; only Embree's traversal is float32, refined in float64), so
  this pair is the float32-against-float64 comparison that exists.

Each render is one process, 64x64 tiles, timed around render_tile (the World build is timed
apart: `build_s`). Error: RMSE of linear RGB against the reference, and mean FLIP (LDR, NVIDIA's
flip-evaluator, on the sRGB-encoded images clamped to [0, 1], i.e. the PNGs, at its default 67
pixels per degree). `bias` is the RMSE against uniform 16 spp at the reference depth with exact
spheres: the error the knob adds with the sampling held fixed. Writes accuracy.json,
accuracy.md and accuracy.png into --out.
"""

from __future__ import annotations

import argparse
import copy
import io
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tracer.imageio import linear_to_srgb8  # noqa: E402
from tracer.parallel import render_parallel  # noqa: E402
from tracer.render import render_tile  # noqa: E402
from tracer.scene import Image, Scene, load_scene  # noqa: E402
from tracer.tiles import tile_grid  # noqa: E402
from tracer.whitted import RAY_KINDS, new_stats  # noqa: E402
from tracer.world import World  # noqa: E402

DEFAULT_SCENES = ["scenes/demo.json", "glass", "shapes"]
TILE = 64
UNIFORM_SPP = (1, 2, 4, 8, 16, 32, 64)
SOBOL_SPP = (2, 4, 8, 16, 32, 64)
THRESHOLDS = (0.1, 0.05, 0.03, 0.02, 0.015, 0.01, 0.007, 0.005)
DEPTHS = tuple(range(9))
MIN_WEIGHTS = (0.3, 0.1, 0.03, 0.01, 0.003, 0.001)
SUBDIVISIONS = (1, 2, 3, 4)
BASE_SPP = 16  # the sampling the depth, weight and tessellation sweeps hold fixed
TARGET_SHARE = 0.4  # adaptive target: uniform-16's RMSE with <= 40 % of its primary rays


# -- scenes --------------------------------------------------------------------------------------
def _doc(objects: list, materials: dict, camera: dict, lights: list) -> dict:
    return {
        "format": "rayfarm/scene@1",
        "camera": camera,
        "image": {"width": 160, "height": 120, "spp": 1, "max_depth": 5, "seed": 0},
        "background": [0.05, 0.06, 0.12],
        "ambient": [1, 1, 1],
        "lights": lights,
        "materials": materials,
        "objects": objects,
    }


FLOOR = {"color": [0.9, 0.9, 0.9], "ka": 0.1, "kd": 0.8,
         "checker": {"color": [0.15, 0.15, 0.2], "size": 1.0}}  # fmt: skip
LIGHTS = [{"type": "point", "position": [5, 8, 6], "color": [0.8, 0.8, 0.8]},
          {"type": "point", "position": [-6, 6, 3], "color": [0.35, 0.35, 0.45]}]  # fmt: skip
PLANE = {"type": "plane", "point": [0, -0.001, 0], "normal": [0, 1, 0], "material": "floor"}


def glass_scene() -> dict:
    """Refraction and reflection: a glass sphere in front of a mirror sphere, over a checker."""
    return _doc(
        [PLANE,
         {"type": "sphere", "center": [0.4, 0.8, 1.3], "radius": 0.8, "material": "glass"},
         {"type": "sphere", "center": [-1.5, 1.0, -0.8], "radius": 1.0, "material": "mirror"},
         {"type": "sphere", "center": [1.9, 0.5, -1.0], "radius": 0.5, "material": "red"}],
        {"floor": FLOOR,
         "glass": {"color": [1, 1, 1], "ka": 0.0, "kd": 0.0, "ks": 0.6, "shininess": 300,
                   "kr": 0.1, "kt": 0.9, "ior": 1.5},
         "mirror": {"color": [0.1, 0.1, 0.1], "ka": 0.0, "kd": 0.1, "ks": 0.8, "shininess": 200,
                    "kr": 0.9},
         "red": {"color": [0.85, 0.2, 0.15], "kd": 0.75, "ks": 0.4, "shininess": 60}},
        {"eye": [0, 1.4, 5.5], "look_at": [0, 0.7, 0], "up": [0, 1, 0], "fov_y_deg": 40},
        LIGHTS,
    )  # fmt: skip


def shapes_scene() -> dict:
    """Mostly local illumination and edges: cone, concave polygon, smooth triangles, spheres."""
    return _doc(
        [PLANE,
         {"type": "sphere", "center": [-1.0, 0.7, 0.0], "radius": 0.7, "material": "gold"},
         {"type": "sphere", "center": [1.2, 0.4, 1.2], "radius": 0.4, "material": "teal"},
         {"type": "polygon", "material": "red",
          "vertices": [[0.6, 0, -1.5], [3.0, 0, -1.5], [3.0, 2.2, -1.5], [1.8, 1.1, -1.5],
                       [0.6, 2.2, -1.5]]},
         {"type": "triangles", "material": "teal",
          "vertices": [[-0.4, 0, 2.0], [0.5, 0, 2.2], [0.0, 0.9, 2.1]], "faces": [[0, 1, 2]],
          "normals": [[-0.3, 0.2, 1], [0.3, 0.2, 1], [0, 0.5, 1]]},
         {"type": "cone", "base": [-2.6, 0, 1.2], "base_radius": 0.4, "apex": [-2.6, 1.3, 1.2],
          "apex_radius": 0.08, "material": "red"}],
        {"floor": FLOOR,
         "gold": {"color": [0.9, 0.65, 0.2], "kd": 0.6, "ks": 0.5, "shininess": 80, "kr": 0.25},
         "teal": {"color": [0.15, 0.6, 0.6], "kd": 0.8, "ks": 0.2, "shininess": 30},
         "red": {"color": [0.85, 0.2, 0.15], "kd": 0.75, "ks": 0.4, "shininess": 60}},
        {"eye": [0, 1.2, 6], "look_at": [0, 0.6, 0], "up": [0, 1, 0], "fov_y_deg": 45},
        LIGHTS,
    )  # fmt: skip


BUILTIN = {"glass": glass_scene, "shapes": shapes_scene}


def load(name: str, width: int, height: int) -> tuple[str, Scene, dict | None]:
    """(label, scene at width x height with seed 0, plain document or None for files)."""
    if name in BUILTIN:
        doc = BUILTIN[name]()
        scene = load_scene(doc)
    else:
        path = Path(name)
        if not path.exists() and (ROOT / path).exists():
            path = ROOT / path
        scene, doc = load_scene(path), None
        name = path.stem
    return name, with_image(scene, width=width, height=height, seed=0), doc


def with_image(scene: Scene, **fields: Any) -> Scene:
    """A copy of scene with image fields replaced (None allowed: e.g. adaptive=None)."""
    data = scene.image.model_dump()  # leaves out adaptive and min_weight at their defaults
    data.update({"adaptive": scene.image.adaptive, "min_weight": scene.image.min_weight})
    data.update(fields)
    return scene.model_copy(update={"image": Image.model_validate(data)})


def tessellate(scene: Scene, subdivisions: int) -> Scene:
    """Every sphere replaced by a `triangles` icosphere on its surface (vertices on the sphere,
    smooth vertex normals = the sphere's normals there); the rest unchanged."""
    import trimesh

    ico = trimesh.creation.icosphere(subdivisions=subdivisions)
    unit = np.asarray(ico.vertices, dtype=np.float64)
    unit /= np.linalg.norm(unit, axis=1)[:, None]
    faces = np.asarray(ico.faces).tolist()
    doc = scene.model_dump(mode="json")
    objects = []
    for obj in doc["objects"]:
        if obj["type"] == "sphere":
            c, r = np.array(obj["center"]), float(obj["radius"])
            obj = {"type": "triangles", "vertices": (c + r * unit).tolist(), "faces": faces,
                   "normals": unit.tolist(), "material": obj["material"]}  # fmt: skip
        objects.append(obj)
    doc["objects"] = objects
    return load_scene(doc, base_dir=scene.base_dir)


# -- measuring -----------------------------------------------------------------------------------
def render(scene: Scene) -> tuple[np.ndarray, float, float, dict]:
    """(image (h, w, 3) float32, render seconds, World build seconds, ray counts), one process."""
    t0 = time.perf_counter()
    world = World(scene)
    build_s = time.perf_counter() - t0
    stats = new_stats()
    img = np.empty((world.height, world.width, 3), dtype=np.float32)
    t0 = time.perf_counter()
    for t in tile_grid(world.width, world.height, TILE):
        img[t.y0 : t.y1, t.x0 : t.x1] = render_tile(world, t, stats)
    return img, time.perf_counter() - t0, build_s, stats


def srgb(img: np.ndarray) -> np.ndarray:
    """The PNG's pixels as float32 in [0, 1] (clamped, sRGB-encoded, 8-bit)."""
    return (linear_to_srgb8(img).astype(np.float32) / 255.0).copy()


def rmse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)))


def flip(ref_srgb: np.ndarray, img: np.ndarray) -> float | None:
    """Mean LDR-FLIP of img against the reference (both as the PNG shows them); None without
    the flip-evaluator package."""
    try:
        import flip_evaluator
    except ImportError:
        return None
    _, mean, _ = flip_evaluator.evaluate(
        ref_srgb, srgb(img), "LDR", inputsRGB=True, applyMagma=False
    )
    return float(mean)


def pareto(points: list[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats in both coordinates (time, error), by time."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    front, best = [], float("inf")
    for i in order:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def oracle_render(doc: dict) -> tuple[np.ndarray, float]:
    """tests/reference_tracer.py's float64 image of a plain document and its seconds (its spawn
    offsets follow each hit, as the tracer's do: tracer/spawn.py)."""
    sys.path.insert(0, str(ROOT / "tests"))
    import reference_tracer

    t0 = time.perf_counter()
    img = reference_tracer.reference_render(doc)
    return img, time.perf_counter() - t0


def measure_scene(label: str, scene: Scene, doc: dict | None, args: argparse.Namespace) -> dict:
    """Every run of one scene: rows of the table, with the Pareto front marked."""
    depth = args.ref_depth
    print(f"{label}: reference, {args.ref_spp} spp, depth {depth} ...", flush=True)
    t0 = time.perf_counter()
    # seed 1: the reference's samples are independent of the measured renders' (seed 0)
    ref_scene = with_image(
        scene, spp=args.ref_spp, max_depth=depth, adaptive=None, min_weight=0, seed=1
    )
    ref, ref_stats = render_parallel(ref_scene, TILE, args.workers)
    ref_s = time.perf_counter() - t0
    ref_srgb = srgb(ref)
    rows: list[dict] = []
    base_img: dict[str, np.ndarray] = {}

    def run(
        method: str, setting: str, sc: Scene, img=None, seconds=None, build_s=0.0, stats=None
    ) -> dict:
        if img is None:
            img, seconds, build_s, stats = render(sc)
        assert np.isfinite(img).all(), f"{label} {method} {setting}: NaN or inf pixels"
        im = sc.image
        row = {
            "method": method,
            "setting": setting,
            "spp": im.spp,
            "max_depth": im.max_depth,
            "min_weight": im.min_weight,
            "adaptive": im.adaptive.model_dump() if im.adaptive else None,
            "seconds": seconds,
            "build_s": build_s,
            "rays": {k: int(stats[k]) for k in RAY_KINDS} if stats else None,
            "eye_per_pixel": stats["eye"] / (im.width * im.height) if stats else 1.0,
            "rmse": rmse(img, ref),
            "flip": flip(ref_srgb, img),
        }
        if "uniform16" in base_img and method in ("max_depth", "min_weight", "tessellated"):
            row["bias_rmse"] = rmse(img, base_img["uniform16"])
        rows.append(row)
        fl = -1.0 if row["flip"] is None else row["flip"]
        print(
            f"  {method:>12} {setting:<14} {seconds:7.2f} s  eye/px {row['eye_per_pixel']:6.2f}"
            f"  rmse {row['rmse']:.5f}  flip {fl:.4f}",
            flush=True,
        )
        return row

    for spp in UNIFORM_SPP:
        sc = with_image(scene, spp=spp, max_depth=depth, adaptive=None, min_weight=0)
        img, seconds, build_s, stats = render(sc)
        if spp == BASE_SPP:
            base_img["uniform16"] = img
        run("uniform", f"spp {spp}", sc, img, seconds, build_s, stats)
    for n in SOBOL_SPP:
        sc = with_image(
            scene,
            spp=1,
            max_depth=depth,
            min_weight=0,
            adaptive={"min_spp": n, "max_spp": n, "threshold": 0},
        )
        run("sobol", f"spp {n}", sc)
    for thr in THRESHOLDS:
        sc = with_image(
            scene,
            spp=1,
            max_depth=depth,
            min_weight=0,
            adaptive={"min_spp": 4, "max_spp": 64, "threshold": thr},
        )
        run("adaptive", f"τ {thr:g}", sc)
    for d in DEPTHS:
        sc = with_image(scene, spp=BASE_SPP, max_depth=d, adaptive=None, min_weight=0)
        run("max_depth", f"depth {d}", sc)
    for w in MIN_WEIGHTS:
        sc = with_image(scene, spp=BASE_SPP, max_depth=depth, adaptive=None, min_weight=w)
        run("min_weight", f"w {w:g}", sc)
    for k in SUBDIVISIONS:
        sc = with_image(
            tessellate(scene, k), spp=BASE_SPP, max_depth=depth, adaptive=None, min_weight=0
        )
        run("tessellated", f"{20 * 4**k} faces", sc)
    if doc is not None and args.oracle and all(o["type"] != "mesh" for o in doc["objects"]):
        odepth = args.oracle_depth
        sc = with_image(scene, spp=1, max_depth=odepth, adaptive=None, min_weight=0)
        ours, seconds, build_s, stats = render(sc)
        run("precision", f"tracer d{odepth}", sc, ours, seconds, build_s, stats)
        odoc = copy.deepcopy(sc.model_dump(mode="json"))
        print(f"  float64 oracle, spp 1, depth {odepth} ...", flush=True)
        theirs, oseconds = oracle_render(odoc)
        row = run(
            "precision", f"oracle d{odepth}", sc, theirs.astype(np.float32), oseconds, 0.0, None
        )
        row["max_abs_vs_tracer"] = float(np.abs(theirs - ours).max())
    front = pareto([(r["seconds"], r["rmse"]) for r in rows])
    for i, r in enumerate(rows):
        r["pareto"] = i in front
    u16 = next(r for r in rows if r["method"] == "uniform" and r["spp"] == BASE_SPP)
    ad = [r for r in rows if r["method"] == "adaptive"]
    cheap = [r for r in ad if r["eye_per_pixel"] <= TARGET_SHARE * u16["eye_per_pixel"]]
    good = [r for r in ad if r["rmse"] <= u16["rmse"]]
    target = {
        "uniform16_rmse": u16["rmse"],
        "uniform16_eye_per_pixel": u16["eye_per_pixel"],
        "best_rmse_within_40pct": min((r["rmse"] for r in cheap), default=None),
        "cheapest_share_reaching_uniform16": min(
            (r["eye_per_pixel"] / u16["eye_per_pixel"] for r in good), default=None
        ),
    }
    target["met"] = bool(
        target["best_rmse_within_40pct"] is not None
        and target["best_rmse_within_40pct"] <= u16["rmse"]
    )
    im = scene.image
    return {
        "scene": label,
        "width": im.width,
        "height": im.height,
        "reference": {
            "spp": args.ref_spp,
            "max_depth": depth,
            "seconds": ref_s,
            "rays": {k: int(ref_stats[k]) for k in RAY_KINDS},
        },
        "rows": rows,
        "target": target,
    }


# -- output --------------------------------------------------------------------------------------
METHOD_STYLE = {
    "uniform": ("tab:blue", "o"),
    "sobol": ("tab:cyan", "v"),
    "adaptive": ("tab:red", "s"),
    "max_depth": ("tab:green", "^"),
    "min_weight": ("tab:purple", "D"),
    "tessellated": ("tab:brown", "P"),
    "precision": ("tab:gray", "X"),
}


def chart(results: list[dict], path: Path) -> None:
    """Error against time, log-log: a row per scene, RMSE and FLIP side by side; each method's
    points joined in its knob's order; the Pareto front (over all methods) dashed and circled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    n = len(results)
    fig, axes = plt.subplots(n, 2, figsize=(11, 3.6 * n), squeeze=False)
    for row_axes, res in zip(axes, results, strict=True):
        for ax, key, name in (
            (row_axes[0], "rmse", "RMSE (linear RGB)"),
            (row_axes[1], "flip", "mean FLIP (LDR)"),
        ):
            rows = [r for r in res["rows"] if r.get(key) is not None and r[key] > 0]
            for method, (colour, marker) in METHOD_STYLE.items():
                pts = [r for r in rows if r["method"] == method]  # in the knob's order
                if not pts:
                    continue
                ax.plot(
                    [r["seconds"] for r in pts],
                    [r[key] for r in pts],
                    marker=marker,
                    color=colour,
                    ms=4,
                    lw=1,
                    label=method,
                )
            front = [rows[i] for i in pareto([(r["seconds"], r[key]) for r in rows])]
            ax.step(
                [r["seconds"] for r in front],
                [r[key] for r in front],
                where="post",
                color="black",
                lw=0.8,
                ls="--",
                label="Pareto front",
            )
            ax.scatter(
                [r["seconds"] for r in front],
                [r[key] for r in front],
                s=60,
                facecolors="none",
                edgecolors="black",
                lw=0.8,
            )
            ax.set_xscale("log")
            ax.set_yscale("log")
            for axis in (ax.xaxis, ax.yaxis):  # ticks at 1, 2, 5 x 10^k, as plain numbers
                axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
                axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
                axis.set_minor_formatter(NullFormatter())
            ax.set_xlabel("render time (s, one process)")
            ax.set_ylabel(name)
            ax.set_title(f"{res['scene']} {res['width']}x{res['height']}: {name}", fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
        row_axes[0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, dpi=72)
    plt.close(fig)
    from PIL import Image as PILImage  # matplotlib's own dependency

    buf.seek(0)  # a 128-colour palette: a third of the bytes, the same chart
    PILImage.open(buf).convert("RGB").quantize(colors=128).save(path, optimize=True)


def markdown(results: list[dict]) -> str:
    """The tables, one per scene."""
    out = []
    for res in results:
        ref = res["reference"]
        out.append(
            f"### {res['scene']} {res['width']}x{res['height']} (reference: {ref['spp']} "
            f"spp, depth {ref['max_depth']}, {ref['seconds']:.1f} s on all cores)\n"
        )
        out.append(
            "| method | setting | time s | build s | eye rays/px | all rays | RMSE | FLIP "
            "| bias RMSE | Pareto |"
        )
        out.append("|---|---|---:|---:|---:|---:|---:|---:|---:|:-:|")
        for r in res["rows"]:
            rays = f"{sum(r['rays'].values()):,}" if r["rays"] else "n/a"
            fl = f"{r['flip']:.4f}" if r["flip"] is not None else "n/a"
            bias = f"{r['bias_rmse']:.5f}" if "bias_rmse" in r else ""
            out.append(
                f"| {r['method']} | {r['setting']} | {r['seconds']:.2f} | "
                f"{r['build_s']:.2f} | {r['eye_per_pixel']:.2f} | {rays} | "
                f"{r['rmse']:.5f} | {fl} | {bias} | {'●' if r['pareto'] else ''} |"
            )
        t = res["target"]
        best = t["best_rmse_within_40pct"]
        share = t["cheapest_share_reaching_uniform16"]
        out.append(
            f"\nTarget (adaptive reaches uniform-16's RMSE {t['uniform16_rmse']:.5f} with <= 40 % "
            f"of its primary rays): {'met' if t['met'] else 'not met'}; best adaptive RMSE within "
            f"40 %: {'n/a' if best is None else f'{best:.5f}'}; fewest primary rays reaching it: "
            f"{'n/a' if share is None else f'{100 * share:.0f} %'}.\n"
        )
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """`rayfarm bench accuracy`: measure, then write accuracy.{json,md,png} into --out."""
    p = argparse.ArgumentParser(prog="rayfarm bench accuracy", description=__doc__.split("\n")[0])
    p.add_argument(
        "scenes",
        nargs="*",
        metavar="SCENE",
        help=f"scene files or built-in names {sorted(BUILTIN)}; "
        f"default: {' '.join(DEFAULT_SCENES)}",
    )
    p.add_argument("--out", required=True, help="folder for accuracy.json, .md and .png")
    p.add_argument("--width", type=int, default=160)
    p.add_argument("--height", type=int, default=120)
    p.add_argument("--ref-spp", type=int, default=256, dest="ref_spp")
    p.add_argument("--ref-depth", type=int, default=12, dest="ref_depth")
    p.add_argument(
        "--oracle-depth",
        type=int,
        default=5,
        dest="oracle_depth",
        help="max_depth of the float64-oracle comparison (spp 1)",
    )
    p.add_argument(
        "--no-oracle",
        action="store_false",
        dest="oracle",
        help="skip the float64 oracle (slow: one Python-level ray at a time)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        help="processes for the reference render",
    )
    args = p.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    t0 = time.perf_counter()
    for name in args.scenes or DEFAULT_SCENES:
        label, scene, doc = load(name, args.width, args.height)
        results.append(measure_scene(label, scene, doc, args))
    doc = {
        "machine": {"cpus": os.cpu_count()},
        "seconds": time.perf_counter() - t0,
        "scenes": results,
    }
    (out / "accuracy.json").write_text(json.dumps(doc, indent=1))
    (out / "accuracy.md").write_text(markdown(results))
    try:
        chart(results, out / "accuracy.png")
    except ImportError:
        print("no matplotlib: the chart needs the bench extra (pip install -e '.[bench]')")
    print(f"wrote {out / 'accuracy.json'}, accuracy.md, accuracy.png ({doc['seconds']:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
