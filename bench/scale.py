"""`make bench-scale`: big worlds (issue 13), rayfarm and POV-Ray 3.7 side by side in one run.

Scenes (generated once into out/bench/scale/, reused while their files exist):

- ``flake6``: SPD's sphereflake at 6 levels (597,871 spheres + SPD's floor square), NFF;
- ``tetra9``: SPD-like tetra, 262,144 triangles (``p 3``), NFF (bench/spd_gen.py);
- ``mount9``: SPD-like fractal mountain, 524,288 triangles + 4 glass spheres, NFF;
- ``bunny1m`` / ``bunny10m``: the shared Stanford bunny, trimesh-subdivided to 1.1 M and
  10.0 M triangles (the 10 M one: 4.4 M subdivided once more on its first 1.87 M faces), a binary
  PLY the scene's ``mesh`` reads; POV-Ray gets the same triangles as one ``mesh2``;
- ``spheres100k``: 100,000 spheres inline in a scene-v1 JSON document (a jittered grid).

Every scene renders at 512x512, 1 ray per pixel, depth 5, on every core: rayfarm as
``python -m tracer.cli render X -o X.exr --width 512 --height 512 --spp 1 --max-depth 5 --workers
N`` (its EXR carries load, build and trace seconds and the ray counts), POV-Ray as
``povray +IX.pov +W512 +H512 -A +WTN -D`` on bench/povray.py's translation of the same scene
(parse and trace seconds and ray counts from its statistics). Wall time from spawn to exit, CPU
time of the process tree and peak RSS (summed over the tree, polled; and the largest single
process' high-water mark) by bench/spd.py's run_timed. Each pair runs back to back, rayfarm first,
``--repeat`` times (default 3); the table gives medians.

    python bench/scale.py                       # all but bunny10m
    RAYFARM_BENCH_10M=1 python bench/scale.py   # with bunny10m (one run each: ~10 GB of text
                                                # for POV-Ray to parse, minutes per run)
    python bench/scale.py --scenes tetra9 spheres100k --repeat 1

Results: a table on stdout and bench/results/scale.json; docs/benchmarks.md ("Big worlds against
POV-Ray") has a measured run and its reading.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from measure import save_results
from povray import ensure_povray, to_pov
from run import cores, read_rayfarm_stats
from spd import become_subreaper, run_pov, run_timed
from spd_gen import nff

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
OUT = ROOT / "out" / "bench" / "scale"
BUNNY = ROOT.parent / "shared" / "scenes" / "meshes" / "stanford-bunny.obj"
SCENES = ("flake6", "tetra9", "mount9", "bunny1m", "bunny10m", "spheres100k")
KINDS = ("eye", "shadow", "reflected", "refracted")


# --- scenes --------------------------------------------------------------------------------------
def _doc_of_nff(text: str) -> dict[str, Any]:
    sys.path.insert(0, str(ROOT))
    from tracer.loaders.nff import parse_nff

    return parse_nff(text)


def _subdivided_bunny(target: str) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    mesh = trimesh.load(BUNNY, force="mesh", process=False)
    v, f = mesh.vertices, mesh.faces
    for _ in range(2 if target == "bunny1m" else 3):
        v, f = trimesh.remesh.subdivide(v, f)
    if target == "bunny10m":  # 4.4 M -> 10.0 M: subdivide the first 1.87 M faces once more
        v, f = trimesh.remesh.subdivide(v, f, face_index=np.arange(1_870_000))
    return np.asarray(v, np.float64), np.asarray(f, np.int64)


def _mesh2(v: np.ndarray, f: np.ndarray, out) -> None:
    """POV-Ray's mesh2 of the triangles, written a million rows per %-format (no row loop)."""
    out.write(f"mesh2 {{\n vertex_vectors {{ {len(v)},\n")
    for a in range(0, len(v), 1 << 20):
        rows = v[a : a + (1 << 20)]
        out.write(("<%.9g,%.9g,%.9g>\n" * len(rows)) % tuple(rows.ravel().tolist()))
    out.write(" }\n face_indices {" + f" {len(f)},\n")
    for a in range(0, len(f), 1 << 20):
        rows = f[a : a + (1 << 20)]
        out.write(("<%d,%d,%d>\n" * len(rows)) % tuple(rows.ravel().tolist()))
    out.write(" }\n")


def _bunny_doc(ply: str, v: np.ndarray) -> dict[str, Any]:
    lo, hi = v.min(axis=0), v.max(axis=0)
    c, r = (lo + hi) / 2, float(np.linalg.norm(hi - lo)) / 2
    return {
        "format": "rayfarm/scene@1",
        "camera": {"eye": [float(c[0]), float(c[1] + 0.2 * r), float(c[2] + 2.6 * r)],
                   "look_at": c.tolist(), "up": [0.0, 1.0, 0.0], "fov_y_deg": 40.0},
        "image": {"width": 512, "height": 512, "spp": 1, "max_depth": 5, "seed": 0},
        "background": [0.078, 0.361, 0.753], "ambient": [1.0, 1.0, 1.0],
        "lights": [{"type": "point", "position": [float(c[0] + 4 * r), float(c[1] + 6 * r),
                                                  float(c[2] + 5 * r)], "color": [1.0, 1.0, 1.0]}],
        "materials": {"clay": {"color": [0.8, 0.7, 0.6], "ka": 0.1, "kd": 0.8, "ks": 0.2,
                               "shininess": 20.0}},
        "objects": [{"type": "mesh", "path": ply, "smooth": False, "material": "clay"}],
    }  # fmt: skip


def _spheres_doc(n: int = 100_000) -> dict[str, Any]:
    rng = np.random.default_rng(13)
    side = int(np.ceil(n ** (1 / 3)))
    g = np.stack(np.meshgrid(*[np.arange(side)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    centres = (g + rng.uniform(-0.2, 0.2, g.shape)) / side * 2.0 - 1.0
    radii = rng.uniform(0.2, 0.4, n) / side
    mats = ["mirror" if k % 7 == 0 else "matte" for k in range(n)]
    objs = [{"type": "sphere", "center": c, "radius": r, "material": m}
            for c, r, m in zip(centres.tolist(), radii.tolist(), mats, strict=True)]  # fmt: skip
    return {
        "format": "rayfarm/scene@1",
        "camera": {"eye": [2.2, 1.6, 2.8], "look_at": [0.0, 0.0, 0.0], "up": [0.0, 1.0, 0.0],
                   "fov_y_deg": 45.0},
        "image": {"width": 512, "height": 512, "spp": 1, "max_depth": 5, "seed": 0},
        "background": [0.078, 0.361, 0.753], "ambient": [1.0, 1.0, 1.0],
        "lights": [{"type": "point", "position": [4.0, 5.0, 3.0], "color": [0.8, 0.8, 0.8]},
                   {"type": "point", "position": [-3.0, 4.0, 4.0], "color": [0.4, 0.4, 0.4]}],
        "materials": {"matte": {"color": [0.9, 0.5, 0.3], "kd": 0.8},
                      "mirror": {"color": [0.9, 0.9, 0.9], "kd": 0.2, "ks": 0.5,
                                 "shininess": 50.0, "kr": 0.6}},
        "objects": objs,
    }  # fmt: skip


def make_scene(name: str) -> tuple[Path, Path]:
    """(rayfarm's scene file, POV-Ray's .pov) of a scene, generated if missing."""
    OUT.mkdir(parents=True, exist_ok=True)
    pov = OUT / f"{name}.pov"
    if name in ("flake6", "tetra9", "mount9"):
        src = OUT / f"{name}.nff"
        if not (src.exists() and pov.exists()):
            kind, size = {"flake6": ("balls", 6), "tetra9": ("tetra", 9), "mount9": ("mount", 9)}[
                name
            ]
            text = nff(kind, size)
            src.write_text(text)
            pov.write_text(to_pov(_doc_of_nff(text)))
        return src, pov
    if name == "spheres100k":
        src = OUT / "spheres100k.json"
        if not (src.exists() and pov.exists()):
            doc = _spheres_doc()
            src.write_text(json.dumps(doc, separators=(",", ":")))
            pov.write_text(to_pov(doc))
        return src, pov
    src, ply = OUT / f"{name}.json", OUT / f"{name}.ply"
    if not (src.exists() and pov.exists() and ply.exists()):
        import trimesh

        v, f = _subdivided_bunny(name)
        trimesh.Trimesh(v, f, process=False).export(ply)  # binary PLY
        doc = _bunny_doc(ply.name, v)
        src.write_text(json.dumps(doc, indent=1))
        head = to_pov({**doc, "objects": []})
        with pov.open("w") as out:
            out.write(head)
            _mesh2(v, f, out)
            out.write(" texture { M_clay }\n}\n")
    return src, pov


# --- runs ----------------------------------------------------------------------------------------
def run_rayfarm(scene: Path, exr: Path, workers: int) -> dict[str, Any]:
    exr.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "tracer.cli", "render", str(scene), "-o", str(exr)]
    cmd += ["--width", "512", "--height", "512", "--spp", "1", "--max-depth", "5"]
    cmd += ["--workers", str(workers), "--quiet"]
    run, cpu = run_timed(cmd, cwd=ROOT)
    if run.returncode != 0 or not exr.exists():
        return {"error": f"rayfarm failed ({run.returncode}): {run.output[-1500:]}"}
    st = read_rayfarm_stats(exr)
    return {
        "wall_s": run.wall_s, "cpu_s": cpu, "peak_rss_tree_mib": run.peak_rss_tree_mib,
        "maxrss_single_mib": run.maxrss_single_mib, "load_s": st.get("load_seconds"),
        "build_s": st.get("build_seconds"), "trace_s": st.get("render_seconds"),
        "tiles_cpu_s": st.get("trace_seconds"), "rays": {k: st.get(f"rays_{k}") for k in KINDS},
    }  # fmt: skip


def _median(runs: list[dict[str, Any]], key: str) -> float | None:
    vals = [r[key] for r in runs if r.get(key) is not None]
    return statistics.median(vals) if vals else None


def summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    keys = ("wall_s", "cpu_s", "peak_rss_tree_mib", "maxrss_single_mib", "load_s", "build_s",
            "trace_s", "parse_s")  # fmt: skip
    out = {k: _median(runs, k) for k in keys}
    out["wall_range"] = [min(r["wall_s"] for r in runs), max(r["wall_s"] for r in runs)]
    out["rays"] = sum(v or 0 for v in runs[0]["rays"].values())
    out["runs"] = len(runs)
    return out


def _f(x: Any, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def print_table(res: dict[str, Any]) -> None:
    head = ("| scene | renderer | load / parse s | build s | trace s | wall s (min-max) | CPU s "
            "| rays | peak RSS tree / largest MiB | wall ratio |")  # fmt: skip
    print(head)
    print("|" + " --- |" * 10)
    for name, r in res["scenes"].items():
        rf, pv = r["rayfarm"], r["povray"]
        ratio = rf["wall_s"] / pv["wall_s"] if rf.get("wall_s") and pv.get("wall_s") else None
        for who, s in (("rayfarm", rf), ("POV-Ray", pv)):
            if "error" in s:
                print(f"| {name} | {who} | {s['error'][:80]} |")
                continue
            lo, hi = s["wall_range"]
            first = s["load_s"] if who == "rayfarm" else s["parse_s"]
            print(f"| {name} | {who} | {_f(first)} | {_f(s.get('build_s'))} | "
                  f"{_f(s['trace_s'])} | {_f(s['wall_s'])} ({lo:.2f}-{hi:.2f}) | "
                  f"{_f(s['cpu_s'])} | {s['rays']:,} | {_f(s['peak_rss_tree_mib'], '.0f')} / "
                  f"{_f(s['maxrss_single_mib'], '.0f')} | "
                  f"{_f(ratio) if who == 'rayfarm' else ''} |")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--scenes", nargs="+", choices=SCENES)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    big = os.environ.get("RAYFARM_BENCH_10M") == "1"
    names = args.scenes or [s for s in SCENES if s != "bunny10m" or big]
    if ensure_povray() is None:
        print("error: no povray (apt-get install povray)", file=sys.stderr)
        return 2
    become_subreaper()
    n = cores()
    started = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
    res: dict[str, Any] = {"cores": n, "started": started, "load_avg_start": os.getloadavg()}
    res["scenes"] = {}
    for name in names:
        t0 = time.perf_counter()
        src, pov = make_scene(name)
        print(f"{name}: scene files ready in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
        repeat = 1 if name == "bunny10m" else args.repeat
        rf_runs, pv_runs = [], []
        for k in range(repeat):
            load = os.getloadavg()[0]
            rf_runs.append(run_rayfarm(src, OUT / f"{name}.exr", n))
            pv_runs.append(run_pov(pov, OUT / f"{name}_pov.png", 512, n))
            for who, r in (("rayfarm", rf_runs[-1]), ("povray", pv_runs[-1])):
                if "error" in r:
                    print(f"{name} {who}: {r['error']}", file=sys.stderr)
            rf_s, pv_s = rf_runs[-1].get("wall_s", 0), pv_runs[-1].get("wall_s", 0)
            print(f"{name} run {k + 1}/{repeat} (load {load:.1f}): rayfarm {rf_s:.2f} s, "
                  f"POV-Ray {pv_s:.2f} s", file=sys.stderr)  # fmt: skip
        ok_rf = [r for r in rf_runs if "error" not in r]
        ok_pv = [r for r in pv_runs if "error" not in r]
        res["scenes"][name] = {
            "rayfarm": summary(ok_rf) if ok_rf else rf_runs[0],
            "povray": summary(ok_pv) if ok_pv else pv_runs[0],
            "raw": {"rayfarm": rf_runs, "povray": pv_runs},
        }
    res["load_avg_end"] = os.getloadavg()
    print_table(res)
    save_results(BENCH / "results" / "scale.json", res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
