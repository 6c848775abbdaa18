"""`rayfarm jobs`: list and operate jobs through the API (farm-api.md "Operating jobs").

    rayfarm jobs                          the jobs, newest first
    rayfarm jobs show ID                  one job, its tiles by state, its failed tiles and
                                          the workers kept off it (blocked_workers)
    rayfarm jobs cancel|pause|resume|retry|finish|rm ID   (finish: a progressive job ends
                                          after its current pass)
    rayfarm jobs priority ID N

All take --server (RAYFARM_SERVER) and --token (RAYFARM_TOKEN; else rayfarm up's admin.token).
"""

from __future__ import annotations

import json
import sys

import httpx

from .remote import Remote, add_client_options, refused, resolve_token, unreachable

ACTIONS = {"cancel": "cancel", "pause": "pause", "resume": "resume", "retry": "retry",
           "finish": "finish"}  # fmt: skip
VERBS = ("list", "show", *ACTIONS, "rm", "priority")
USAGE = ("rayfarm jobs [list | show ID | cancel|pause|resume|retry|finish|rm ID | "
         "priority ID N]")  # fmt: skip


def add_jobs_command(sub) -> None:
    j = sub.add_parser("jobs", help="list jobs; show, cancel, pause, resume, retry, finish, rm "
                       "one; change its priority", usage=USAGE)  # fmt: skip
    j.add_argument("verb", nargs="?", default="list", choices=VERBS)
    j.add_argument("args", nargs="*", help="ID, and N for priority")
    add_client_options(j)


def _row(job: dict) -> str:
    pct = f"{job['progress']:.0%}"
    eta = f"{job['eta_s']:.0f} s" if job.get("eta_s") is not None else "-"
    passes = f"{job['pass']}/{job['passes']}" if job.get("progressive") else "-"
    return (f"{job['id']:<13} {job['status']:<10} {pct:>5} {job['tiles_done']:>6}/"
            f"{job['tiles_total']:<6} {passes:>6} {job['priority']:>5} {eta:>8}  "
            f"{job['name']}")  # fmt: skip


def cmd_jobs(args) -> int:
    need = {"list": 0, "show": 1, "rm": 1, "priority": 2, **dict.fromkeys(ACTIONS, 1)}
    if len(args.args) != need[args.verb]:
        print(f"rayfarm jobs {args.verb}: expected {need[args.verb]} argument(s); usage: {USAGE}",
              file=sys.stderr)  # fmt: skip
        return 2
    with Remote(args.server, resolve_token(args.token)) as farm:
        try:
            return _run(farm, args.verb, args.args)
        except httpx.HTTPError as err:
            return unreachable(args.server, err)


def _run(farm: Remote, verb: str, rest: list[str]) -> int:
    http = farm.http
    if verb == "list":
        r = http.get("/jobs", params={"limit": 1000})
        if r.status_code != 200:
            return refused("listing jobs", r)
        print(f"{'ID':<13} {'STATUS':<10} {'DONE':>5} {'TILES':>13} {'PASSES':>6} {'PRIO':>5} "
              f"{'ETA':>8}  NAME")  # fmt: skip
        for job in r.json():
            print(_row(job))
        return 0
    job = rest[0]
    if verb == "show":
        r = http.get(f"/jobs/{job}")
        if r.status_code != 200:
            return refused(f"showing job {job}", r)
        tiles = http.get(f"/jobs/{job}/tiles", params={"detail": "true"})
        out = r.json()
        if tiles.status_code == 200:
            states: dict[str, int] = {}
            for t in tiles.json()["tiles"]:
                states[t["state"]] = states.get(t["state"], 0) + 1
            out["tiles_by_state"] = states
            out["blocked_workers"] = tiles.json().get("blocked_workers", [])  # kept off the job
            failed = [t for t in tiles.json()["tiles"] if t["state"] == "failed"]
            if failed:
                out["failed_tiles"] = [{k: t[k] for k in ("tile", "worker", "attempts", "error")}
                                       for t in failed[:20]]  # fmt: skip
        print(json.dumps(out, indent=2))
        return 0
    if verb == "rm":
        r = http.delete(f"/jobs/{job}")
        if r.status_code != 204:
            return refused(f"removing job {job}", r)
        print(f"job {job} removed")
        return 0
    if verb == "priority":
        try:
            priority = int(rest[1])
        except ValueError:
            print(f"rayfarm jobs priority: N must be an integer, not {rest[1]!r}", file=sys.stderr)
            return 2
        r = http.patch(f"/jobs/{job}", json={"priority": priority})
        if r.status_code != 200:
            return refused(f"changing job {job}'s priority", r)
        print(_row(r.json()))
        return 0
    r = http.post(f"/jobs/{job}/{ACTIONS[verb]}")
    if r.status_code != 200:
        return refused(f"{verb} job {job}", r)
    print(_row(r.json()))
    return 0
