"""`make bench`: the lecture's performance slide, rendered by rayfarm and POV-Ray side by side.

Workload (bench/seeds_scene.py): 1280x1024, 10 rays per pixel, 600 spheres + 400 triangles + a
checker floor, mirror and Phong materials, 2 point lights, depth 3. Both renderers run in this one
process run, one after the other, with every core; the table gives their ratio.

    python bench/run.py                                  # the full workload
    python bench/run.py --width 320 --height 256 --spp 2 # a quick check
    python bench/run.py --skip-povray
    python bench/run.py --preview                        # also bench/results/seeds_pov_small.png
    python bench/run.py --floor-full                     # Embree floor at the full size too

After the side-by-side table comes the Embree floor (bench/floor.py: rayfarm's own rays replayed
through Embree alone, in this process, by default at half the width and height).
docs/benchmarks.md has measured tables.

Memory, both polled from /proc every 0.2 s (see bench/measure.py): "peak RSS tree" is the largest
sum of VmRSS over the child and all its descendants (shared pages counted in each process, spikes
shorter than a poll missed); "max RSS single" is the largest VmHWM (the kernel's per-process peak)
of any one process in the tree.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from measure import run_measured, save_results
from povray import ensure_povray, run_povray, to_pov
from seeds_scene import write_scene

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
RESULTS = BENCH / "results"


def pov_aa(spp: int) -> tuple[str, ...]:
    """POV-Ray antialiasing options for about spp camera rays per pixel.

    +A0.0 +AM1 +Rn traces 1 ray per pixel plus n*n supersamples in (nearly) every pixel, so spp 10
    is +A0.0 +AM1 +R3, the workload's setting; spp 1 turns antialiasing off.
    """
    if spp <= 1:
        return ("-A",)
    return ("+A0.0", "+AM1", f"+R{max(1, round(math.sqrt(spp - 1)))}")


def cores() -> int:
    """CPU cores this process may use."""
    return len(os.sched_getaffinity(0))


def rayfarm_exe() -> str | None:
    """The rayfarm console script of the venv running this script, else the one on PATH."""
    local = Path(sys.executable).parent / "rayfarm"
    return str(local) if local.exists() else shutil.which("rayfarm")


# --- rayfarm's own ray counts --------------------------------------------------------------------
def read_rayfarm_stats(exr_path: str | Path) -> dict[str, Any]:
    """The "rayfarm:*" metadata attributes of an EXR written by rayfarm, prefix stripped.

    rayfarm writes rays_eye, rays_shadow, rays_reflected, rays_refracted, rays_embree (Embree
    queries), embree_seconds, render_seconds, worker_seconds, spp, max_depth and scene_hash.
    OpenImageIO's EXR writer drops uint64 and double attributes, so
    counts come as int32 or, past 2**31, as decimal strings (turned back into ints here).
    A missing file, OpenImageIO or attribute gives {} or leaves the key out.
    """
    try:
        import OpenImageIO as oiio
    except ImportError:
        return {}
    if not Path(exr_path).is_file():
        return {}
    inp = oiio.ImageInput.open(str(exr_path))
    if inp is None:
        oiio.geterror()  # clear it, or OIIO complains at exit
        return {}
    try:
        return {
            a.name.split(":", 1)[1]: _number(a.value)
            for a in inp.spec().extra_attribs
            if a.name.startswith("rayfarm:")
        }
    finally:
        inp.close()


def _number(value: Any) -> Any:
    """A numeric string as int or float (EXR keeps no 64-bit ints: big counts may be text)."""
    if isinstance(value, str):
        for kind in (int, float):
            try:
                return kind(value)
            except ValueError:
                pass
    return value


def run_rayfarm(scene: Path, out_exr: Path, spp: int, workers: int) -> dict[str, Any]:
    """Render with the rayfarm CLI as a subprocess; timings, memory and its stats, or an error."""
    exe = rayfarm_exe()
    if exe is None:
        return {"error": "no rayfarm command (is the project installed in the venv?)"}
    cmd = [exe, "render", str(scene), "-o", str(out_exr), "--spp", str(spp)]
    cmd += ["--workers", str(workers)]
    run = run_measured(cmd, cwd=ROOT)
    result: dict[str, Any] = {"command": cmd, "wall_s": run.wall_s}
    if run.returncode != 0 or not out_exr.exists():
        result["error"] = f"rayfarm render failed (exit {run.returncode}): {run.output[-1500:]}"
        return result
    result["peak_rss_tree_mib"] = run.peak_rss_tree_mib
    result["maxrss_single_mib"] = run.maxrss_single_mib
    result["stats"] = read_rayfarm_stats(out_exr)
    result["rays_total"] = rayfarm_rays_total(result["stats"])
    return result


# --- Embree floor --------------------------------------------------------------------------------
def embree_floor(scene: Path, width: int, height: int, spp: int) -> dict[str, Any] | None:
    """The same rays traced by Embree alone with no shading: the floor under rayfarm's time.

    bench/floor.py, in this process (single-threaded, so at the size given, normally a reduced
    one): {"wall_s": floor seconds, "rays_total": logical rays, "render_s": rayfarm's single
    process render time, "ratio": render_s / wall_s, ...}; {"error": ...} if it fails.
    """
    try:
        from floor import embree_floor as measure
    except ImportError as err:
        return {"error": f"cannot import bench/floor.py: {err}"}
    print(f"Embree floor: {width}x{height}, spp {spp}, one process ...", flush=True)
    try:
        return measure(scene, width, height, spp)
    except Exception as err:  # the side-by-side table is still worth printing
        return {"error": f"{type(err).__name__}: {err}"}


# --- the table -----------------------------------------------------------------------------------
def _fmt(x: Any, spec: str = ",.0f") -> str:
    return "n/a" if x is None else format(x, spec)


def _ratio(a: float | None, b: float | None) -> str:
    return "n/a" if not a or not b else f"{a / b:.2f}"


def rayfarm_rays_total(stats: dict[str, Any]) -> int | None:
    """Camera + shadow + reflected + refracted rays, as POV-Ray counts them; None if unknown."""
    if "rays_total" in stats:
        return stats["rays_total"]
    kinds = ("rays_eye", "rays_shadow", "rays_reflected", "rays_refracted")
    return sum(stats[k] for k in kinds) if all(k in stats for k in kinds) else None


def print_table(res: dict[str, Any]) -> None:
    """Side-by-side table: rayfarm, POV-Ray and their ratio."""
    rf, pov = res.get("rayfarm") or {}, res.get("povray") or {}
    rf_ok = "error" not in rf and bool(rf)
    stats = rf.get("stats", {}) if rf_ok else {}
    rows = [
        ("wall time (s)", rf.get("wall_s") if rf_ok else None, pov.get("wall_s"), ".2f"),
        ("own render time (s)", stats.get("render_seconds"), pov.get("trace_time_s"), ".2f"),
        ("rays, all kinds", rayfarm_rays_total(stats), pov.get("rays_total"), ",.0f"),
        ("  camera rays", stats.get("rays_eye"), pov.get("camera_rays"), ",.0f"),
        ("  shadow rays", stats.get("rays_shadow"), pov.get("shadow_rays"), ",.0f"),
        ("  reflected rays", stats.get("rays_reflected"), pov.get("reflected_rays"), ",.0f"),
        ("  refracted rays", stats.get("rays_refracted"), pov.get("refracted_rays"), ",.0f"),
        ("peak RSS tree (MiB)", rf.get("peak_rss_tree_mib"), pov.get("peak_rss_tree_mib"), ".0f"),
        ("max RSS single (MiB)", rf.get("maxrss_single_mib"), pov.get("maxrss_single_mib"), ".0f"),
        ("Embree queries", stats.get("rays_embree"), None, ",.0f"),
    ]
    w = res["workload"]
    print(f"\nseeds workload {w['width']}x{w['height']}, spp {w['spp']}, {w['cores']} cores")
    print(f"{'':22}{'rayfarm':>14}{'POV-Ray':>14}{'rayfarm/POV':>13}")
    for name, a, b, spec in rows:
        print(f"{name:22}{_fmt(a, spec):>14}{_fmt(b, spec):>14}{_ratio(a, b):>13}")
    if rf.get("error"):
        print(f"\nrayfarm: {rf['error'].strip()}")
    if pov.get("error"):
        print(f"\nPOV-Ray: {pov['error']}")


# --- main ----------------------------------------------------------------------------------------
def render_preview(work: Path) -> Path:
    """The workload at 320x256, one ray per pixel, by POV-Ray: bench/results/seeds_pov_small.png."""
    scene = write_scene(work / "seeds_small.json", width=320, height=256, spp=1)
    pov = work / "seeds_small.pov"
    pov.write_text(to_pov(json.loads(scene.read_text())))
    out = RESULTS / "seeds_pov_small.png"
    run_povray(pov, out, 320, 256, threads=cores(), extra=("-A",))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=1024)
    ap.add_argument("--spp", type=int, default=10)
    ap.add_argument("--workers", type=int, default=cores(), help="rayfarm workers and POV threads")
    ap.add_argument("--skip-povray", action="store_true")
    ap.add_argument("--skip-rayfarm", action="store_true")
    ap.add_argument("--preview", action="store_true", help="also write seeds_pov_small.png")
    ap.add_argument("--skip-floor", action="store_true", help="no Embree-floor table")
    ap.add_argument(
        "--floor-full",
        action="store_true",
        help="Embree floor at the workload's size (default: half its width and height)",
    )
    ap.add_argument("--work-dir", type=Path, default=ROOT / "out" / "bench")
    ap.add_argument("--json", type=Path, default=RESULTS / "seeds.json")
    args = ap.parse_args(argv)

    work: Path = args.work_dir
    work.mkdir(parents=True, exist_ok=True)
    RESULTS.mkdir(parents=True, exist_ok=True)
    scene = write_scene(work / "seeds.json", width=args.width, height=args.height, spp=args.spp)
    doc = json.loads(scene.read_text())
    res: dict[str, Any] = {
        "workload": {
            "name": "seeds",
            "width": args.width,
            "height": args.height,
            "spp": args.spp,
            "cores": args.workers,
            "max_depth": doc["image"]["max_depth"],
            "objects": len(doc["objects"]),
        },
        "machine": {
            "node": platform.node(),
            "cpus": os.cpu_count(),
            "python": sys.version.split()[0],
        },
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }

    if not args.skip_rayfarm:
        print(f"rayfarm: rendering {scene} ...", flush=True)
        res["rayfarm"] = run_rayfarm(scene, work / "seeds_rayfarm.exr", args.spp, args.workers)

    if not args.skip_povray:
        if ensure_povray() is None:
            res["povray"] = {"error": "povray is not installed and apt-get could not install it"}
        else:
            pov = work / "seeds.pov"
            pov.write_text(to_pov(doc))
            print(f"POV-Ray: rendering {pov} ...", flush=True)
            res["povray"] = run_povray(
                pov,
                work / "seeds_povray.png",
                args.width,
                args.height,
                args.workers,
                pov_aa(args.spp),
            )
            if args.preview:
                print(f"POV-Ray preview: {render_preview(work)}")

    if not args.skip_floor:
        div = 1 if args.floor_full else 2
        fw, fh = max(args.width // div, 1), max(args.height // div, 1)
        res["embree_floor"] = embree_floor(scene, fw, fh, args.spp)

    print_table(res)
    floor = res.get("embree_floor")
    if floor and "error" not in floor:
        from floor import print_floor

        print_floor(floor)
    elif floor:
        print(f"\nEmbree floor: {floor['error']}")
    save_results(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
