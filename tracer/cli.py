"""`rayfarm render`: renders on this machine, without Redis (the farm's commands: service.cli)."""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time
from pathlib import Path


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _nonnegative(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="rayfarm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    add_render_command(sub)
    add_convert_command(sub)
    return parser


def add_render_command(sub) -> None:
    r = sub.add_parser("render", help="render a scene on this machine, on all cores")
    r.add_argument("scene", help="scene document (.json, .yaml)")
    r.add_argument("-o", "--output", required=True, help="output image, .png or .exr")
    r.add_argument("--width", type=_positive)
    r.add_argument("--height", type=_positive)
    r.add_argument("--spp", type=_positive, help="samples per pixel")
    r.add_argument("--max-depth", type=_nonnegative, dest="max_depth")
    r.add_argument("--workers", type=_positive, default=os.cpu_count() or 1, help="processes")
    r.add_argument("--tile-size", type=_positive, dest="tile_size",
                   help="tile edge (default: 64, or 128 at spp < 4 on images of 8+ such tiles "
                        "per worker; the image does not depend on it)")  # fmt: skip
    r.add_argument("--quiet", action="store_true", help="no progress bar")


def cmd_render(args) -> int:
    from . import native
    from .identity import scene_hash
    from .imageio import write_image
    from .loading import load_scene
    from .parallel import render_parallel
    from .scene import SceneError
    from .tiles import auto_tile_size

    out = Path(args.output)
    if out.suffix.lower() not in (".png", ".exr"):
        print(f"rayfarm: output must end in .png or .exr: {out}", file=sys.stderr)
        return 2
    loading = time.perf_counter()
    try:
        scene = load_scene(args.scene)
        overrides = {k: getattr(args, k) for k in ("width", "height", "spp", "max_depth")}
        overrides = {k: v for k, v in overrides.items() if v is not None}
        if overrides:
            scene = scene.with_image(**overrides)
    except SceneError as err:
        print(f"rayfarm: invalid scene {args.scene}:\n{err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"rayfarm: cannot read {args.scene}: {err}", file=sys.stderr)
        return 2
    load_seconds = time.perf_counter() - loading
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(total=1, unit="tile", desc=out.name, mininterval=0.5)

    # the scene's hash (for the image's metadata) is computed while the tiles render: the
    # thread starts with the first finished tile, after the pool has forked
    hashing: dict = {}

    def progress(done: int, total: int) -> None:
        if not hashing:
            hashing["thread"] = threading.Thread(
                target=lambda: hashing.setdefault("hash", scene_hash(scene)), daemon=True
            )
            hashing["thread"].start()
        if bar is None:
            return
        if bar.total != total:
            bar.reset(total=total)
        bar.update(done - bar.n)

    try:
        native.load()
    except RuntimeError as err:  # the compiled kernel is missing or cannot load: names the fix
        print(f"rayfarm: {err}", file=sys.stderr)
        return 2
    tile = args.tile_size or auto_tile_size(
        scene.image.width, scene.image.height, scene.image.spp, args.workers
    )
    start = time.perf_counter()
    try:
        img, stats = render_parallel(scene, tile, args.workers, progress)
    except SceneError as err:  # mesh files are read when the scene is built
        print(f"rayfarm: invalid scene {args.scene}:\n{err}", file=sys.stderr)
        return 2
    finally:
        if bar:
            bar.close()
    seconds = time.perf_counter() - start
    if hashing:
        hashing["thread"].join()
    meta = {
        "rayfarm:scene_hash": hashing.get("hash") or scene_hash(scene),
        "rayfarm:spp": scene.image.spp,
        "rayfarm:max_depth": scene.image.max_depth,
        "rayfarm:load_seconds": float(load_seconds),  # reading and validating the scene
        "rayfarm:build_seconds": float(stats.get("build_seconds", 0.0)),  # World(scene)
        "rayfarm:trace_seconds": float(stats.get("seconds", 0.0)),  # tiles, summed over workers
        "rayfarm:render_seconds": float(seconds),
        "rayfarm:worker_seconds": float(stats.get("seconds", 0.0)),
        "rayfarm:embree_seconds": float(stats.get("embree_s", 0.0)),
    }
    for kind in ("eye", "shadow", "reflected", "refracted"):
        meta[f"rayfarm:rays_{kind}"] = int(stats.get(kind, 0))
    meta["rayfarm:rays_embree"] = int(stats.get("embree_rays", 0))
    meta["rayfarm:kernel"] = "native"  # the hits stage (the only one since the numpy walk went)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_image(out, img, meta)
    if not args.quiet:
        rays = sum(int(stats.get(k, 0)) for k in ("eye", "shadow", "reflected", "refracted"))
        print(
            f"{out}: {scene.image.width}x{scene.image.height}, spp {scene.image.spp}, "
            f"{rays:,} rays in {seconds:.2f} s ({rays / max(seconds, 1e-9) / 1e6:.2f} Mrays/s)",
            file=sys.stderr,
        )
        print(
            f"load {load_seconds:.2f} s, build {stats.get('build_seconds', 0.0):.2f} s, "
            f"trace {stats.get('seconds', 0.0):.2f} s (tiles, summed over {args.workers} "
            f"workers)",
            file=sys.stderr,
        )
    return 0


# -- convert: NFF <-> scene-v1 JSON/YAML (tracer.loaders.convert) ---------------------------------
def add_convert_command(sub) -> None:
    c = sub.add_parser(
        "convert",
        help="convert a scene between NFF and scene-v1 JSON/YAML",
        description="Convert IN to OUT; each is .nff, .json, .yaml or .yml (by suffix).",
    )
    c.add_argument("input", metavar="IN", help="scene to read (.nff, .json, .yaml, .yml)")
    c.add_argument("output", metavar="OUT", help="file to write (.nff, .json, .yaml, .yml)")
    c.add_argument(
        "--lossy",
        action="store_true",
        help="skip (with a warning) what the output cannot express instead of failing",
    )


def cmd_convert(args) -> int:
    from .loaders.convert import convert_file
    from .scene import SceneError

    try:
        scene, warnings = convert_file(args.input, args.output, lossy=args.lossy)
    except SceneError as err:
        print(f"rayfarm: cannot convert {args.input}:\n{err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"rayfarm: cannot convert {args.input}: {err}", file=sys.stderr)
        return 2
    for w in warnings:
        print(f"rayfarm: warning: {w}", file=sys.stderr)
    print(f"{args.output}: {len(scene.objects)} objects", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return cmd_convert(args) if args.command == "convert" else cmd_render(args)


if __name__ == "__main__":
    sys.exit(main())
