"""Light simulated workers for bench/farm_sim.py: the worker protocol's Redis calls, in the order
worker/loop.py's Worker makes them through worker/queue.py's Queue, from asyncio coroutines on a
minimal RESP2 client, so that a thousand of them fit beside Redis on two cores (a thousand real
Workers, two threads each on redis-py, leave Redis no CPU here).

The keys, the scripts (their text, hence their SHA1), the protocol's constants and the commands'
arguments are the ones queue.py uses: keys from worker/keys.py, scripts from queue._SCRIPTS,
constants from queue.py. What this file repeats is the sequence: Worker.next_tile
(active_jobs, blocked_on, take_new with start.lua, take_expired every lease/4 when idle), the idle
wait on rf:events, the render's liveness check every STOP_CHECK_S, commit.lua, and the heartbeat
every HEARTBEAT_S on its own connection (renew.lua when rendering, then the record, the alive
key, rf:workers, the drain flag). `farm_sim.py --threads` runs the real Worker instead, and its
commands per tile are the check on this one.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import os
import time

from worker.keys import (
    GROUP,
    K_ACTIVE,
    K_ASSEMBLE,
    K_EVENTS,
    K_JOBS,
    K_STATS,
    K_WAKE,
    K_WORKERS,
    k_alive,
    k_blocked,
    k_cost,
    k_done,
    k_events,
    k_job,
    k_pixels,
    k_settled,
    k_spp,
    k_state,
    k_tile_log,
    k_tiles,
    k_worker,
)
from worker.loop import STOP_CHECK_S, WorkerConfig
from worker.queue import _SCRIPTS, ALIVE_BEATS, CONSTANTS, LIVE, TILE_SECONDS_BUCKETS

SHA = {name: hashlib.sha1(text.encode()).hexdigest() for name, text in _SCRIPTS.items()}


class RespError(Exception):
    pass


def encode(*args) -> bytes:
    out = [b"*%d\r\n" % len(args)]
    for a in args:
        b = a if isinstance(a, bytes) else str(a).encode()
        out.append(b"$%d\r\n%s\r\n" % (len(b), b))
    return b"".join(out)


class Conn:
    """One connection; commands in order, replies parsed (RESP2)."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter):
        self.r, self.w = reader, writer

    @classmethod
    async def open(cls, host: str, port: int) -> Conn:
        return cls(*await asyncio.open_connection(host, port))

    async def _reply(self):
        line = await self.r.readline()
        kind, rest = line[:1], line[1:-2]
        if kind == b"+":
            return rest
        if kind == b"-":
            return RespError(rest.decode())
        if kind == b":":
            return int(rest)
        if kind == b"$":
            n = int(rest)
            return None if n < 0 else (await self.r.readexactly(n + 2))[:-2]
        if kind == b"*":
            n = int(rest)
            return None if n < 0 else [await self._reply() for _ in range(n)]
        raise RespError(f"unexpected reply {line!r}")

    async def call(self, *args):
        self.w.write(encode(*args))
        reply = await self._reply()
        if isinstance(reply, RespError):
            raise reply
        return reply

    async def pipeline(self, commands: list[tuple]) -> list:
        self.w.write(b"".join(encode(*c) for c in commands))
        return [await self._reply() for _ in commands]

    async def script(self, name: str, keys: list, args: list):
        return await self.call("EVALSHA", SHA[name], len(keys), *keys, *CONSTANTS, *args)


def _s(b) -> str:
    return b.decode() if isinstance(b, bytes) else str(b)


class SimTile:
    __slots__ = ("job", "rev", "tile", "rect", "scene", "entry")

    def __init__(self, entry: bytes, fields: list):
        f = {_s(fields[i]): _s(fields[i + 1]) for i in range(0, len(fields), 2)}
        self.job, self.rev, self.tile, self.scene = f["job"], f["rev"], int(f["tile"]), f["scene"]
        self.rect = [int(f["x0"]), int(f["y0"]), int(f["x1"]), int(f["y1"])]
        self.entry = _s(entry)


class AsyncSimWorker:
    """One simulated worker: Worker.run's loop and Worker._beat_loop as two coroutines."""

    def __init__(self, name: str, seconds: dict[str, list[float]], payload: bytes,
                 cfg: WorkerConfig, stop_check_s: float = STOP_CHECK_S):  # fmt: skip
        self.id, self.seconds, self.payload, self.cfg = name, seconds, payload, cfg
        self.stop_check_s = stop_check_s
        self.current: SimTile | None = None
        self.tiles_done = self.tiles_aborted = self.looks = 0
        self.busy_s = 0.0
        self.take_s: list[float] = []
        self.commit_s: list[float] = []
        self.last_event = "$"
        self.last_reclaim = 0.0
        self.stopping = False

    async def run(self, host: str, port: int) -> None:
        main, beat = await Conn.open(host, port), await Conn.open(host, port)
        self.started = time.time()
        await self._beat(beat)
        beats = asyncio.ensure_future(self._beat_loop(beat))
        while not self.stopping:
            t = time.perf_counter()
            tile = await self.next_tile(main)
            if tile is None:
                self.looks += 1
                res = await main.call("XREAD", "COUNT", 100, "BLOCK", int(self.cfg.poll_s * 1000),
                                      "STREAMS", K_EVENTS, self.last_event)  # fmt: skip
                for _stream, entries in res or []:
                    if entries:
                        self.last_event = _s(entries[-1][0])
                continue
            self.take_s.append(time.perf_counter() - t)
            await self.process(main, tile)
        beats.cancel()
        await main.call("DEL", k_alive(self.id))  # worker_gone
        await main.call("HSET", k_worker(self.id), "current", "", "exited_at", repr(time.time()))
        for c in (main, beat):
            c.w.close()

    async def next_tile(self, c: Conn) -> SimTile | None:
        items = await c.call("ZREVRANGE", K_ACTIVE, 0, 63, "WITHSCORES")  # active_jobs
        if not items:
            return None
        ids = [_s(j) for j in items[0::2]]
        prio = [float(p) for p in items[1::2]]
        created = await c.call("ZMSCORE", K_JOBS, *ids)
        made = [float(x) if x is not None else 0.0 for x in created]
        jobs = [ids[i] for i in sorted(range(len(ids)), key=lambda i: (-prio[i], made[i]))]
        hits = await c.pipeline([("SISMEMBER", k_blocked(j), self.id) for j in jobs])
        jobs = [j for j, hit in zip(jobs, hits, strict=True) if not hit]  # blocked_on
        if not jobs:
            return None
        for job in jobs:  # take_new
            try:
                res = await c.call("XREADGROUP", "GROUP", GROUP, self.id, "COUNT", 1, "STREAMS",
                                   k_tiles(job), ">")  # fmt: skip
            except RespError:
                continue
            for _stream, entries in res or []:
                for entry, fields in entries:
                    await c.script("start", [k_job(job), k_events(job), K_EVENTS],
                                   [job, repr(time.time())])  # fmt: skip
                    return SimTile(entry, fields)
        if time.monotonic() - self.last_reclaim > self.cfg.lease_ms / 4000:  # take_expired
            self.last_reclaim = time.monotonic()
            for job in jobs:
                cursor = "0-0"
                for _ in range(1000):  # as Queue.take_expired: 10 x COUNT entries per call
                    try:
                        res = await c.call("XAUTOCLAIM", k_tiles(job), GROUP, self.id,
                                           self.cfg.lease_ms, cursor, "COUNT", 1)  # fmt: skip
                    except RespError:
                        break
                    cursor = _s(res[0])
                    for entry in res[1]:
                        if entry and entry[1] is not None:
                            await c.call("XPENDING", k_tiles(job), GROUP, entry[0], entry[0], 1)
                            return SimTile(entry[0], entry[1])
                    if cursor == "0-0":
                        break
        return None

    async def process(self, c: Conn, tile: SimTile) -> str:
        self.current = tile
        times = self.seconds[tile.scene]
        seconds = times[tile.tile % len(times)]
        end = time.perf_counter() + seconds
        while (left := end - time.perf_counter()) > 0:  # the render's should_stop
            await asyncio.sleep(min(left, self.stop_check_s))
            if left > self.stop_check_s:
                status, rev = await c.call("HMGET", k_job(tile.job), "status", "revision")
                if status is None or _s(status) not in LIVE or _s(rev or b"") != tile.rev:
                    self.current = None
                    self.tiles_aborted += 1
                    return "aborted"
        t = time.perf_counter()
        bucket = next((str(b) for b in TILE_SECONDS_BUCKETS if seconds <= b), "+Inf")
        keys = [k_job(tile.job), k_done(tile.job), k_pixels(tile.job), k_tiles(tile.job),
                k_events(tile.job), K_EVENTS, K_STATS, K_ASSEMBLE, K_ACTIVE, K_WAKE,
                k_tile_log(tile.job), k_state(tile.job), k_spp(tile.job), k_settled(tile.job),
                k_cost(tile.job)]  # fmt: skip
        # pass 1 of a plain job: no progressive state, samples per pixel or next cost
        args = [tile.job, tile.rev, tile.tile, tile.entry, self.id, self.payload, 0,
                repr(float(seconds)), json.dumps(tile.rect), repr(time.time()), bucket, 1, "",
                "", "0.0"]  # fmt: skip
        outcome = _s(await c.script("commit", keys, args))
        self.current = None
        self.commit_s.append(time.perf_counter() - t)
        if outcome == "committed":
            self.tiles_done += 1
            self.busy_s += seconds
        return outcome

    async def _beat(self, c: Conn) -> None:
        tile = self.current
        if tile is not None:
            await c.script("renew", [k_tiles(tile.job)], [tile.entry, self.id])
        now = time.time()
        info = {"host": "sim", "pid": os.getpid(), "started_at": repr(self.started),
                "current": f"{tile.job}:{tile.tile}" if tile else "",
                "tiles_done": self.tiles_done, "tiles_aborted": self.tiles_aborted, "rays": 0,
                "busy_s": repr(self.busy_s), "rays_per_s": "0.0",
                "heartbeat": repr(now)}  # fmt: skip
        flat = [x for kv in info.items() for x in kv]
        ttl_ms = int(ALIVE_BEATS * self.cfg.heartbeat_s * 1000)
        await c.pipeline([("HSET", k_worker(self.id), *flat),
                          ("SET", k_alive(self.id), "1", "PX", ttl_ms),
                          ("ZADD", K_WORKERS, int(now * 1000), self.id),
                          ("HGET", k_worker(self.id), "drain")])  # fmt: skip

    async def _beat_loop(self, c: Conn) -> None:
        while True:
            await asyncio.sleep(self.cfg.heartbeat_s)
            await self._beat(c)


def run_process(host: str, port: int, names: list[str], seconds: dict, payload_bytes: int,
                stop_check_s: float, stop, out) -> None:  # fmt: skip
    """A process of simulated workers until `stop` (a multiprocessing Event) is set; puts their
    figures on `out` (farm_sim.py's _worker_proc's)."""
    try:
        import uvloop

        uvloop.install()
    except ImportError:
        pass
    payload = bytes(payload_bytes)

    async def main() -> list[AsyncSimWorker]:
        workers = [AsyncSimWorker(n, seconds, payload, WorkerConfig(name=n), stop_check_s)
                   for n in names]  # fmt: skip
        tasks = []
        for w in workers:
            tasks.append(asyncio.ensure_future(w.run(host, port)))
            await asyncio.sleep(0.002)  # no thousand connects at once
        while not stop.is_set():
            await asyncio.sleep(0.2)
            for t in tasks:
                if t.done() and t.exception() is not None:
                    raise t.exception()
        for w in workers:
            w.stopping = True
        await asyncio.wait(tasks, timeout=30)
        return workers

    workers = asyncio.run(main())
    out.put(worker_report(workers))


def worker_report(workers) -> dict:
    """What a process of simulated workers reports (asyncio ones or real Workers on threads):
    the take and commit latencies, looks for work, tiles done and aborted."""
    return {
        "take_s": [x for w in workers for x in w.take_s],
        "commit_s": [x for w in workers for x in w.commit_s],
        "looks": sum(w.looks for w in workers),
        "tiles": sum(w.tiles_done for w in workers),
        "aborted": sum(w.tiles_aborted for w in workers),
    }
