"""`make bench-spd`: Eric Haines' SPD suite, rayfarm and POV-Ray 3.7 side by side.

The seven classic scenes at their default size (balls_s4, gears_s4, mount_s6, rings_s7,
teapot_s12, tetra_s6, tree_s11), 512x512, one ray per pixel, depth 5, every core. For each scene,
one after the other in this one run:

1. **load, build** (this process, one core): ``load_scene(X.nff)`` (NFF → validated scene-v1),
   then ``World(scene)`` (the primitive tables in normalised space, the compiled kernel's
   Embree scene and its BVH). Every worker of a parallel render repeats the build for itself,
   in parallel with the others.
2. **rayfarm** (a subprocess, timed from spawn to exit = what a user waits for):
   ``rayfarm render X.nff -o X.exr --width 512 --height 512 --spp 1 --max-depth 5 --workers N``.
   From its EXR metadata (``rayfarm:*``): ``render_seconds`` = the wall time of
   ``render_parallel`` inside the CLI (pool start-up, each worker's World build, the tiles),
   ``worker_seconds`` = the sum over tiles of ``render_tile`` time (so ``/ N`` is the trace time
   per core), and the ray counts (eye, shadow, reflected, refracted). The EXR is written instead
   of a PNG to get the counts and the linear values; ``-o X.png`` writes ``linear_to_srgb8`` of
   the same pixels (the PNG written here is exactly that), a few ms of difference in wall time.
3. **POV-Ray 3.7** on SPD's own ``spd/pov/X.pov``:
   ``povray +Iwrap.pov +OX.png +W512 +H512 -A +WTN -D``, where ``wrap.pov`` is
   ``global_settings { max_trace_level 6 adc_bailout 0 }`` followed by ``#include "X.pov"``: SPD's
   .pov files set neither (POV's defaults are max_trace_level 5, counting the camera ray as level
   1, so 4 bounces, and adc_bailout 1/255, which drops rays of low weight); rayfarm's depth 5 is
   the camera ray plus 5 generations, i.e. POV's level 6, and rayfarm has no weight cut-off.
   ``--pov-defaults`` runs the .pov files untouched. Parse + bounding and trace times, and the ray
   counts (camera = pixels + samples, shadow = "Shadow Ray Tests", reflected, refracted) are POV's
   own statistics.
4. **image difference** to SPD's reference PNG (``spd/reference/<name>.png``, 512x512): the mean
   absolute difference in 8-bit levels over all pixels and channels, as a sanity check only (NFF
   cannot carry the .pov files' materials, SPD samples pixel corners). SPD's references store
   colours unencoded (no gamma), rayfarm's PNG is sRGB-encoded: ``sRGB`` compares rayfarm's PNG,
   ``linear`` the linear EXR values clamped and quantised to 8 bits without any encoding (the
   like-for-like one), ``POV`` POV's own PNG (it writes unencoded values for these pre-3.7 scenes:
   no ``assumed_gamma``).

    python bench/spd.py                              # all seven, 512x512
    python bench/spd.py --scenes balls_s4 tetra_s6   # a subset
    python bench/spd.py --size 256 --repeat 3        # smaller; best of 3 wall times per renderer

Results: a table on stdout and bench/results/spd.json. docs/benchmarks.md ("SPD suite") has a
measured run and its reading.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import re
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from measure import run_measured, save_results
from povray import ensure_povray, parse_stats
from run import cores, rayfarm_exe, read_rayfarm_stats

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
RESULTS = BENCH / "results"
SPD_DIR = ROOT.parent / "shared" / "scenes" / "spd"  # beside the checkout: nff/, pov/, reference/
MISSING_SPD = (
    "the full-size SPD scenes are not in the repository (tests/data/spd has small sizes only): "
    f"point --spd-dir at a folder with SPD 3.14's nff/, pov/ and reference/ (default {SPD_DIR})"
)
SCENES = ("balls_s4", "gears_s4", "mount_s6", "rings_s7", "teapot_s12", "tetra_s6", "tree_s11")
KINDS = ("eye", "shadow", "reflected", "refracted")


def pov_rays(stats: dict[str, Any]) -> dict[str, int]:
    """POV's counts by rayfarm's kinds: eye = Pixels + Samples, shadow = Shadow Ray Tests (cache
    hits are among them), reflected = Reflected Rays, refracted = Refracted + Transmitted Rays
    (POV counts a ray through a transmitter as "transmitted" when it does not bend, e.g. where
    its non-solid polygons leave the ray in the same medium; rayfarm calls every one refracted).
    """
    return {
        "eye": stats.get("camera_rays", 0),
        "shadow": stats.get("shadow_rays", 0),
        "reflected": stats.get("reflected_rays", 0),
        "refracted": stats.get("refracted_rays", 0) + stats.get("transmitted_rays", 0),
    }


def become_subreaper() -> bool:
    """Make this process the subreaper of its descendants (Linux prctl PR_SET_CHILD_SUBREAPER).

    The rayfarm CLI never waits for its multiprocessing forkserver (nor the resource tracker):
    they outlive it for ~0.2 s as orphans, and their CPU time (the pool workers' included, which
    the forkserver reaps) would otherwise go to init, not to this process's RUSAGE_CHILDREN."""
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _reap_orphans(timeout_s: float = 10.0) -> None:
    """Wait for descendants re-parented to this process (see become_subreaper)."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            pid, _ = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            time.sleep(0.01)


def run_timed(cmd: list[str], cwd: Path | None = None) -> tuple[Any, float]:
    """bench/measure.py's run_measured plus the CPU time (user + sys, s) of the child's tree.

    The CPU time is getrusage(RUSAGE_CHILDREN) after the child and its orphaned descendants were
    reaped, minus before: every process of the run, pool workers included (with
    become_subreaper). Less sensitive than wall time to other jobs on a shared machine."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    run = run_measured(cmd, cwd=cwd)
    _reap_orphans()
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return run, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


# --- rayfarm -------------------------------------------------------------------------------------
def load_and_build(nff: Path, size: int, depth: int) -> dict[str, Any]:
    """load_scene and World(scene) in this process, timed separately (seconds)."""
    from tracer.loading import load_scene
    from tracer.world import World

    t0 = time.perf_counter()
    scene = load_scene(nff)
    t1 = time.perf_counter()
    scene = scene.with_image(width=size, height=size, spp=1, max_depth=depth)
    t2 = time.perf_counter()
    world = World(scene)
    t3 = time.perf_counter()
    prims = world.prims
    out = {
        "load_s": t1 - t0,
        "build_s": t3 - t2,
        "objects": len(scene.objects),
        "exact_triangles": prims.n_triangles,
        "analytic": prims.n_analytic,
    }
    del world, scene
    return out


def run_rayfarm(nff: Path, out_exr: Path, size: int, depth: int, workers: int) -> dict[str, Any]:
    """The CLI as a subprocess: wall time, memory, and the stats from its EXR's metadata."""
    exe = rayfarm_exe()
    if exe is None:
        return {"error": "no rayfarm command (is the project installed in the venv?)"}
    out_exr.unlink(missing_ok=True)
    cmd = [exe, "render", str(nff), "-o", str(out_exr), "--width", str(size)]
    cmd += ["--height", str(size), "--spp", "1", "--max-depth", str(depth)]
    cmd += ["--workers", str(workers), "--quiet"]
    run, cpu = run_timed(cmd, cwd=ROOT)
    res: dict[str, Any] = {"command": cmd, "wall_s": run.wall_s, "cpu_s": cpu}
    if run.returncode != 0 or not out_exr.exists():
        res["error"] = f"rayfarm render failed (exit {run.returncode}): {run.output[-1500:]}"
        return res
    res["peak_rss_tree_mib"] = run.peak_rss_tree_mib
    res["maxrss_single_mib"] = run.maxrss_single_mib
    stats = read_rayfarm_stats(out_exr)
    res["stats"] = stats
    res["render_s"] = stats.get("render_seconds")
    res["tiles_cpu_s"] = stats.get("worker_seconds")
    res["embree_cpu_s"] = stats.get("embree_seconds")
    res["rays"] = {k: stats.get(f"rays_{k}") for k in KINDS}
    return res


# --- POV-Ray -------------------------------------------------------------------------------------
def pov_wrapper(pov: Path, work: Path, level: int | None) -> Path:
    """A .pov setting max_trace_level `level` and adc_bailout 0, then including SPD's file;
    SPD's file itself for level None."""
    if level is None:
        return pov
    wrap = work / f"{pov.stem}_level{level}.pov"
    wrap.write_text(
        "// bench/spd.py: rayfarm's depth rules around SPD's own file\n"
        f"global_settings {{ max_trace_level {level} adc_bailout 0 }}\n"
        f'#include "{pov.resolve()}"\n'
    )
    return wrap


def run_pov(pov: Path, out_png: Path, size: int, threads: int) -> dict[str, Any]:
    """povray +I +O +W +H -A +WT -D: wall time, memory, POV's statistics."""
    from shutil import which

    cmd = [which("povray") or "povray", f"+I{pov}", f"+O{out_png}", f"+W{size}", f"+H{size}"]
    cmd += ["-A", f"+WT{threads}", "-D"]
    out_png.unlink(missing_ok=True)
    run, cpu = run_timed(cmd)
    if run.returncode != 0:
        return {"command": cmd, "error": f"povray failed ({run.returncode}): {run.output[-1500:]}"}
    stats = parse_stats(run.output)
    m = re.search(r"Bounding Time:.*?\(([\d.]+) seconds\)", run.output)
    stats["bounding_time_s"] = float(m.group(1)) if m else 0.0
    m = re.search(r"Max Level:\s+(\d+)/(\d+)", run.output)
    if m:
        stats["max_level"] = f"{m.group(1)}/{m.group(2)}"
    return {
        "command": cmd,
        "wall_s": run.wall_s,
        "cpu_s": cpu,
        "peak_rss_tree_mib": run.peak_rss_tree_mib,
        "maxrss_single_mib": run.maxrss_single_mib,
        "parse_s": stats.get("parse_time_s", 0.0) + stats["bounding_time_s"],
        "trace_s": stats.get("trace_time_s"),
        "rays": pov_rays(stats),
        "stats": stats,
    }


# --- images --------------------------------------------------------------------------------------
def _rgb8(path: Path) -> np.ndarray | None:
    from tracer.imageio import read_image

    if not path.is_file():
        return None
    px, _ = read_image(path)
    px = np.asarray(px)
    if px.dtype != np.uint8:
        return None
    return px[..., :3].astype(np.int16)


def _mad(a: np.ndarray | None, b: np.ndarray | None) -> float | None:
    if a is None or b is None or a.shape != b.shape:
        return None
    return float(np.abs(a - b).mean())


def image_diffs(ref_png: Path, rf_exr: Path, rf_png: Path, pov_png: Path) -> dict[str, Any]:
    """Mean absolute 8-bit differences to SPD's reference; writes rayfarm's sRGB PNG."""
    from tracer.imageio import linear_to_srgb8, read_image, write_image

    ref = _rgb8(ref_png)
    out: dict[str, Any] = {"reference": str(ref_png)}
    lin8 = srgb8 = None
    if rf_exr.is_file():
        lin, _ = read_image(rf_exr)
        lin = np.asarray(lin, dtype=np.float32)[..., :3]
        write_image(rf_png, lin)  # what `rayfarm render -o X.png` writes
        srgb8 = linear_to_srgb8(lin).astype(np.int16)
        lin8 = np.round(np.clip(lin.astype(np.float64), 0.0, 1.0) * 255.0).astype(np.int16)
    out["mad_srgb"] = _mad(srgb8, ref)
    out["mad_linear"] = _mad(lin8, ref)
    out["mad_pov"] = _mad(_rgb8(pov_png), ref)
    out["mad_rayfarm_linear_vs_pov"] = _mad(lin8, _rgb8(pov_png))
    return out


# --- the table -----------------------------------------------------------------------------------
def _f(x: Any, spec: str) -> str:
    return "n/a" if x is None else format(x, spec)


def _ratio(a: Any, b: Any) -> float | None:
    return None if not a or not b else a / b


def geomean(xs: list[float]) -> float | None:
    xs = [x for x in xs if x and x > 0]
    return math.exp(sum(map(math.log, xs)) / len(xs)) if xs else None


def print_tables(res: dict[str, Any]) -> None:
    w = res["workload"]
    n = w["cores"]
    rows = res["scenes"]
    print(
        f"\nSPD suite {w['size']}x{w['size']}, 1 ray/pixel, depth {w['max_depth']}, {n} cores "
        f"(rayfarm: {n} workers; POV-Ray: +WT{n}); times in seconds"
    )
    print(
        f"{'':11}{'rayfarm, 1 core':>14}{f'rayfarm CLI, {n} workers':>30}  |"
        f"{f'POV-Ray, {n} threads':>29}  |{'rayfarm / POV':>14}"
    )
    print(
        f"{'scene':11}{'load':>7}{'build':>7}{'render':>8}{'trace':>7}{'wall':>7}{'cpu':>8}  |"
        f"{'parse':>7}{'trace':>7}{'wall':>7}{'cpu':>8}  |{'wall':>7}{'cpu':>7}"
    )
    ratios, cpu_ratios = [], []
    for name, r in rows.items():
        rf, pv, lb = r.get("rayfarm", {}), r.get("povray") or {}, r.get("load_build", {})
        tiles = rf.get("tiles_cpu_s")
        ratio = _ratio(rf.get("wall_s"), pv.get("wall_s"))
        cpu_ratio = _ratio(rf.get("cpu_s"), pv.get("cpu_s"))
        ratios.append(ratio)
        cpu_ratios.append(cpu_ratio)
        print(
            f"{name:11}{_f(lb.get('load_s'), '.2f'):>7}{_f(lb.get('build_s'), '.2f'):>7}"
            f"{_f(rf.get('render_s'), '.2f'):>8}{_f(tiles and tiles / n, '.2f'):>7}"
            f"{_f(rf.get('wall_s'), '.2f'):>7}{_f(rf.get('cpu_s'), '.2f'):>8}  |"
            f"{_f(pv.get('parse_s'), '.2f'):>7}{_f(pv.get('trace_s'), '.2f'):>7}"
            f"{_f(pv.get('wall_s'), '.2f'):>7}{_f(pv.get('cpu_s'), '.2f'):>8}  |"
            f"{_f(ratio, '.2f'):>7}{_f(cpu_ratio, '.2f'):>7}"
        )
    gm = geomean([x for x in ratios if x])
    gm_cpu = geomean([x for x in cpu_ratios if x])
    res["geomean_wall_ratio"] = gm
    res["geomean_cpu_ratio"] = gm_cpu
    print(
        f"{'geometric mean (target for wall <= 1.0)':>93}  |{_f(gm, '.2f'):>7}"
        f"{_f(gm_cpu, '.2f'):>7}"
    )
    print(
        "load, build: load_scene and World(scene) in the benchmark process; render: "
        "render_parallel's wall time\ninside the CLI (pool start, each worker's World, tiles); "
        f"trace: the tiles' render_tile time / {n}; wall: the\nsubprocess, spawn to exit; cpu: "
        "user + sys of its process tree; parse: POV's parse + bounding time."
    )

    print("\nrays: rayfarm / POV-Ray (ratio)")
    print(f"{'scene':11}" + "".join(f"{k:>31}" for k in KINDS))
    for name, r in rows.items():
        rf = (r.get("rayfarm") or {}).get("rays", {})
        pv = (r.get("povray") or {}).get("rays", {})
        cells = []
        for k in KINDS:
            a, b = rf.get(k), pv.get(k)
            q = _ratio(a, b)
            qs = f"({q:.3f})" if q else ("(=)" if a == b == 0 else "(n/a)")
            cells.append(f"{_f(a, ',d'):>11} /{_f(b, ',d'):>10} {qs:>7}")
        print(f"{name:11}" + "".join(f"{c:>31}" for c in cells))

    traced = {k: r for k, r in rows.items() if r.get("povray_traced")}
    if traced:
        lvl = next(iter(traced.values()))["povray_traced"]["max_trace_level"]
        print(
            f"\nsecondary rays POV-Ray traced (its counts at max_trace_level {lvl}: the run at "
            f"{lvl + 1} also counts\nthe rays it creates at level {lvl + 1} and drops untraced): "
            "rayfarm / POV-Ray (ratio)"
        )
        print(f"{'scene':11}" + "".join(f"{k:>31}" for k in ("reflected", "refracted")))
        for name, r in traced.items():
            rf = (r.get("rayfarm") or {}).get("rays", {})
            pv = r["povray_traced"].get("rays") or {}
            cells = []
            for k in ("reflected", "refracted"):
                a, b = rf.get(k), pv.get(k)
                q = _ratio(a, b)
                qs = f"({q:.3f})" if q else ("(=)" if a == b == 0 else "(n/a)")
                cells.append(f"{_f(a, ',d'):>11} /{_f(b, ',d'):>10} {qs:>7}")
            print(f"{name:11}" + "".join(f"{c:>31}" for c in cells))

    print("\nimage difference to SPD's reference PNG (mean |difference|, 8-bit levels)")
    print(
        f"{'scene':11}{'rayfarm sRGB PNG':>18}{'rayfarm linear':>16}{'POV-Ray PNG':>13}"
        f"{'rayfarm lin vs POV':>20}"
    )
    for name, r in rows.items():
        d = r.get("image", {})
        print(
            f"{name:11}{_f(d.get('mad_srgb'), '.1f'):>18}{_f(d.get('mad_linear'), '.1f'):>16}"
            f"{_f(d.get('mad_pov'), '.1f'):>13}{_f(d.get('mad_rayfarm_linear_vs_pov'), '.1f'):>20}"
        )
    for name, r in rows.items():
        for who in ("rayfarm", "povray"):
            err = (r.get(who) or {}).get("error")
            if err:
                print(f"\n{name} {who}: {err.strip()}")


# --- main ----------------------------------------------------------------------------------------
def best(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """The run with the smallest wall time (all wall times kept in `wall_s_all`)."""
    ok = [r for r in runs if "error" not in r]
    if not ok:
        return runs[-1]
    pick = dict(min(ok, key=lambda r: r["wall_s"]))
    pick["wall_s_all"] = [r["wall_s"] for r in ok]
    return pick


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument(
        "--scenes",
        nargs="+",
        default=list(SCENES),
        metavar="NAME",
        help=f"SPD files to run (default: {' '.join(SCENES)})",
    )
    ap.add_argument("--size", type=int, default=512, help="image width and height (default 512)")
    ap.add_argument("--depth", type=int, default=5, help="max depth (default 5, SPD's)")
    ap.add_argument("--workers", type=int, default=cores(), help="rayfarm workers and POV threads")
    ap.add_argument("--repeat", type=int, default=1, help="runs per renderer; the fastest is kept")
    ap.add_argument(
        "--pov-defaults",
        action="store_true",
        help="run SPD's .pov files untouched (POV's max_trace_level 5, adc_bailout "
        "1/255) instead of rayfarm's depth rules",
    )
    ap.add_argument(
        "--no-pov-traced",
        dest="pov_traced",
        action="store_false",
        help="skip the second POV run one level lower (the secondary rays POV traced, "
        "not only created)",
    )
    ap.add_argument("--skip-povray", action="store_true")
    ap.add_argument(
        "--spd-dir",
        type=Path,
        default=SPD_DIR,
        help=f"SPD 3.14's folder with nff/, pov/ and reference/ (default {SPD_DIR})",
    )
    ap.add_argument("--work-dir", type=Path, default=ROOT / "out" / "bench" / "spd")
    ap.add_argument("--json", type=Path, default=RESULTS / "spd.json")
    args = ap.parse_args(argv)
    missing = [n for n in args.scenes if not (args.spd_dir / "nff" / f"{n}.nff").is_file()]
    if missing:
        print(f"no {', '.join(missing)} in {args.spd_dir / 'nff'}: {MISSING_SPD}", file=sys.stderr)
        return 2

    work: Path = args.work_dir
    work.mkdir(parents=True, exist_ok=True)
    subreaper = become_subreaper()
    have_pov = not args.skip_povray and ensure_povray() is not None
    res: dict[str, Any] = {
        "workload": {
            "suite": "SPD 3.14",
            "size": args.size,
            "spp": 1,
            "max_depth": args.depth,
            "cores": args.workers,
            "pov_rules": "defaults"
            if args.pov_defaults
            else f"max_trace_level {args.depth + 1}, adc_bailout 0",
        },
        "columns": {
            "load_s": "load_scene(.nff) in the benchmark process (1 core)",
            "build_s": "World(scene) in the benchmark process (1 core); each worker repeats it",
            "render_s": "render_parallel wall time inside the CLI (rayfarm:render_seconds): "
            "pool start, per-worker World build, tiles",
            "tiles_cpu_s": "sum of render_tile times over all tiles (rayfarm:worker_seconds); "
            "the table's 'trace' is this / workers",
            "wall_s": "the CLI (rayfarm) or povray as a subprocess, spawn to exit",
            "pov parse_s": "POV's Parse Time + Bounding Time",
            "pov trace_s": "POV's Trace Time",
            "cpu_s": "user + sys CPU of the subprocess tree (getrusage of reaped children)",
        },
        "machine": {
            "node": platform.node(),
            "cpus": os.cpu_count(),
            "python": sys.version.split()[0],
            "load_avg_start": os.getloadavg(),
        },
        "cpu_includes_orphans": subreaper,
        "time": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "scenes": {},
    }
    if not args.skip_povray and not have_pov:
        print("POV-Ray: not installed and apt-get could not install it; rayfarm only")
    for name in args.scenes:
        nff = args.spd_dir / "nff" / f"{name}.nff"
        row: dict[str, Any] = {}
        print(f"{name}: load + build ...", flush=True)
        row["load_build"] = load_and_build(nff, args.size, args.depth)
        exr = work / f"{name}_rayfarm.exr"
        print(f"{name}: rayfarm render ...", flush=True)
        runs = [
            run_rayfarm(nff, exr, args.size, args.depth, args.workers) for _ in range(args.repeat)
        ]
        row["rayfarm"] = best(runs)
        pov_png = work / f"{name}_povray.png"
        if have_pov:
            spd_pov = args.spd_dir / "pov" / f"{name}.pov"
            level = None if args.pov_defaults else args.depth + 1
            pov = pov_wrapper(spd_pov, work, level)
            print(f"{name}: POV-Ray ...", flush=True)
            runs = [run_pov(pov, pov_png, args.size, args.workers) for _ in range(args.repeat)]
            row["povray"] = best(runs)
            rays = row["povray"].get("rays") or {}
            if level and args.pov_traced and (rays.get("reflected") or rays.get("refracted")):
                # POV counts the secondary rays it creates at its last level and then drops
                # (level > max_trace_level) without tracing them; the run one level lower
                # counts exactly the ones the run above traced.
                print(f"{name}: POV-Ray at max_trace_level {level - 1} ...", flush=True)
                low = run_pov(
                    pov_wrapper(spd_pov, work, level - 1),
                    work / f"{name}_pov_low.png",
                    args.size,
                    args.workers,
                )
                row["povray_traced"] = {
                    "max_trace_level": level - 1,
                    "rays": low.get("rays"),
                    "error": low.get("error"),
                }
        else:
            pov_png.unlink(missing_ok=True)
        ratio = _ratio(row["rayfarm"].get("wall_s"), (row.get("povray") or {}).get("wall_s"))
        row["wall_ratio"] = ratio
        traced_rays = (row.get("povray_traced") or {}).get("rays") or {}
        row["traced_ray_ratios"] = {
            k: _ratio((row["rayfarm"].get("rays") or {}).get(k), traced_rays.get(k))
            for k in ("reflected", "refracted")
        }
        row["ray_ratios"] = {
            k: _ratio(
                (row["rayfarm"].get("rays") or {}).get(k),
                ((row.get("povray") or {}).get("rays") or {}).get(k),
            )
            for k in KINDS
        }
        ref = args.spd_dir / "reference" / f"{name.split('_')[0]}.png"
        row["image"] = image_diffs(ref, exr, work / f"{name}_rayfarm.png", pov_png)
        res["scenes"][name] = row
    res["machine"]["load_avg_end"] = os.getloadavg()
    print_tables(res)
    save_results(args.json, res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
