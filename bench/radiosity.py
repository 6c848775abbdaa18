"""Radiosity's error against its time (issue 16): patch size and bounces on the demo room.

    python bench/radiosity.py [--size 96] [--ref-patch 0.06] [--json bench/results/radiosity.json]

scenes/radiosity_room.json (a Cornell-like room lit by an emissive ceiling lamp and a point
light) rendered at --size² pixels. The patch-size series (bounces 8) is measured against a
reference with patches of --ref-patch (and 8 bounces); the bounce series (at patch size 0.1)
against 24 bounces at the same patch size, so that each series shows one error alone. Also the
error of the ambient approximation radiosity replaces: the Whitted-only render (ambient term on,
no radiosity) against the reference. Prints RMSE and the largest error (linear RGB, all pixels
and channels), the solve's seconds and patch count, and the render's seconds.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tracer import radiosity  # noqa: E402
from tracer.loading import load_scene  # noqa: E402
from tracer.render import render_image  # noqa: E402
from tracer.world import World  # noqa: E402

SCENE = ROOT / "scenes" / "radiosity_room.json"


def render(scene, patch: float | None, bounces: int | None) -> tuple[np.ndarray, dict]:
    if patch is not None:
        from tracer.scene import Radiosity

        scene = scene.model_copy(update={"radiosity": Radiosity(patch_size=patch,
                                                                bounces=bounces)})  # fmt: skip
    else:
        scene = scene.model_copy(update={"radiosity": None})
    start = time.perf_counter()
    world = World(scene)
    build = time.perf_counter() - start
    start = time.perf_counter()
    img = render_image(world, 64)
    info = {"render_s": time.perf_counter() - start, "build_s": build}
    if world.radiosity is not None:
        sol = world.radiosity
        info.update(patches=len(sol), solve_s=float(sol.seconds),
                    patch_size=float(sol.patch_size) * world.scale,
                    solution_bytes=len(sol.to_bytes()))  # fmt: skip
    return img, info


def errors(img: np.ndarray, ref: np.ndarray) -> dict:
    d = img.astype(np.float64) - ref
    return {"rmse": float(np.sqrt((d * d).mean())), "max": float(np.abs(d).max())}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=96)
    ap.add_argument("--ref-patch", type=float, default=0.06)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--chart", type=Path, help="draw error against time into this PNG")
    ap.add_argument("--from-json", type=Path, help="chart an earlier run's --json, run nothing")
    args = ap.parse_args(argv)
    if args.from_json:
        chart(json.loads(args.from_json.read_text()), args.chart or Path("radiosity.png"))
        return 0
    scene = load_scene(SCENE).with_image(width=args.size, height=args.size)
    radiosity.MAX_PAIRS = 1e8  # the reference's patch size as asked (400 MB of form factors)
    rows = []
    ref, info = render(scene, args.ref_patch, 8)
    print(f"reference: patch {info['patch_size']:.3f}, {info['patches']} patches, solve "
          f"{info['solve_s']:.1f} s", flush=True)  # fmt: skip
    rows.append({"case": "reference", **info})
    for patch in (0.4, 0.25, 0.16, 0.1):
        img, info = render(scene, patch, 8)
        rows.append({"case": f"patch {patch}", **info, **errors(img, ref)})
        print(rows[-1], flush=True)
    deep, _ = render(scene, 0.1, 24)
    for bounces in (0, 1, 2, 4, 8):
        img, info = render(scene, 0.1, bounces)
        rows.append({"case": f"bounces {bounces}", **info, **errors(img, deep)})
        print(rows[-1], flush=True)
    img, info = render(scene, None, None)
    rows.append({"case": "whitted (ambient)", **info, **errors(img, ref)})
    print(rows[-1], flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1))
    if args.chart:
        chart(rows, args.chart)
    return 0


def chart(rows: list[dict], path: Path) -> None:
    """RMSE against time (the solve and the render, one process), log-log: the patch sizes at 8
    bounces and the bounces at patch 0.1, each against its reference, and the Whitted render's
    ambient term (what radiosity replaces) against the fine solution."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for prefix, colour, label in (("patch", "tab:blue", "patch size (8 bounces)"),
                                  ("bounces", "tab:orange", "bounces (patch 0.1)")):  # fmt: skip
        pts = [r for r in rows if r["case"].startswith(prefix) and r.get("rmse")]
        t = [r.get("solve_s", 0.0) + r["render_s"] for r in pts]
        ax.plot(t, [r["rmse"] for r in pts], marker="o", color=colour, ms=4, lw=1, label=label)
        for x, r in zip(t, pts, strict=True):
            ax.annotate(r["case"].split()[1], (x, r["rmse"]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")  # fmt: skip
    amb = next((r for r in rows if r["case"].startswith("whitted")), None)
    if amb is not None:
        ax.axhline(amb["rmse"], color="grey", ls="--", lw=0.8)
        ax.plot([amb["render_s"]], [amb["rmse"]], marker="s", color="grey", ms=5,
                label="Whitted, ambient term (no radiosity)")  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("solve + render time (s, one process)")
    ax.set_ylabel("RMSE (linear RGB) against the reference")
    ax.set_title("radiosity_room.json, 96x96: error against time", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=72)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
