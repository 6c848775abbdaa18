"""`rayfarm up`'s supervisor: its workers and its embedded Redis, kept running.

A thread of its own starts the workers and watches them and Redis twice a second:

- a worker that exits while the farm runs is started again, after a delay that doubles (1, 2,
  4 ... 60 s) while workers keep dying young (within RESTART_WINDOW_S of their start) and is
  back to 1 s once one lived longer, so a worker that cannot start never spins;
- a dead embedded Redis is restarted on its port and data folder (worker.redis_server: it
  reloads its append-only file), with the same backoff if it will not start;
- `stop()` sends every worker SIGTERM (each finishes its tile), waits, SIGKILLs the ones that
  hang, then stops Redis (SIGTERM: it flushes its AOF).

Every child gets PR_SET_PDEATHSIG (SIGTERM when the thread that started it ends): the workers
and a restarted Redis are started by the supervisor's thread, which lives until `stop()` has
stopped them, so even a SIGKILLed `rayfarm up` leaves no process behind.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import threading
import time
from collections.abc import Sequence

from worker.redis_server import RedisServer, RedisServerError, die_with_parent

POLL_S = 0.5  # how often the children are looked at
RESTART_WINDOW_S = 10.0  # a child that dies sooner than this after its start died young
BACKOFF_S = (1.0, 60.0)  # the first and the longest delay before a restart
STOP_TIMEOUT_S = 60.0  # how long workers get to finish their tile on stop


def say(msg: str) -> None:
    print(f"rayfarm up: {msg}", file=sys.stderr, flush=True)


class _Restarts:
    """When to restart a child that keeps dying: the delay doubles while it dies young."""

    def __init__(self) -> None:
        self.delay = 0.0
        self.due = 0.0

    def died(self, lived_s: float) -> float:
        """The delay before the next start, from now."""
        young = lived_s < RESTART_WINDOW_S
        self.delay = min(BACKOFF_S[1], self.delay * 2) if young and self.delay else BACKOFF_S[0]
        self.due = time.monotonic() + self.delay
        return self.delay


class _Slot:
    """One worker: its process (None while waiting to be restarted) and its restarts."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        self.started = 0.0
        self.restarts = _Restarts()


class Supervisor:
    """Run `n` copies of `worker_cmd` (with `env`) and keep them, and `redis` if given, alive."""

    def __init__(
        self,
        worker_cmd: Sequence[str],
        n: int,
        env: dict[str, str],
        redis: RedisServer | None = None,
    ) -> None:
        self.worker_cmd = list(worker_cmd)
        self.env = env
        self.redis = redis
        self.slots = [_Slot() for _ in range(n)]
        self.respawned = 0  # workers started again (tests and the log)
        self._redis_restarts = _Restarts()
        self._stop = threading.Event()
        self._started = threading.Event()
        self._thread = threading.Thread(target=self._run, name="supervisor", daemon=True)

    def start(self) -> Supervisor:
        """Start the workers (from the supervisor's thread) and wait until they are spawned."""
        self._thread.start()
        self._started.wait(30)
        return self

    def worker_pids(self) -> list[int]:
        return [s.proc.pid for s in self.slots if s.proc is not None]

    def stop(self) -> None:
        """Stop the workers, then Redis; returns when they are gone."""
        self._stop.set()
        if self._thread.ident:
            self._thread.join(STOP_TIMEOUT_S + 30)
        elif self.redis is not None:  # never started
            self.redis.stop()

    # -- the supervisor's thread ------------------------------------------------------------------
    def _run(self) -> None:
        try:
            for slot in self.slots:
                self._spawn(slot)
            self._started.set()
            while not self._stop.wait(POLL_S):
                self._check_redis()
                for slot in self.slots:
                    self._check_worker(slot)
        finally:
            self._started.set()
            self._shutdown()

    def _spawn(self, slot: _Slot) -> None:
        # a process group of its own: a terminal's Ctrl-C reaches `rayfarm up` alone, which
        # stops the workers in order (no worker dies mid-tile or is restarted while stopping)
        slot.proc = subprocess.Popen(self.worker_cmd, env=self.env, stdin=subprocess.DEVNULL,
                                     preexec_fn=die_with_parent(), process_group=0)  # fmt: skip
        slot.started = time.monotonic()

    def _check_worker(self, slot: _Slot) -> None:
        if slot.proc is not None:
            code = slot.proc.poll()
            if code is None:
                return
            delay = slot.restarts.died(time.monotonic() - slot.started)
            say(f"worker pid {slot.proc.pid} exited ({code}); starting another in {delay:g} s")
            slot.proc = None
        if time.monotonic() >= slot.restarts.due:
            self._spawn(slot)
            self.respawned += 1
            say(f"worker pid {slot.proc.pid} started")

    def _check_redis(self) -> None:
        srv = self.redis
        if srv is None or srv.running or time.monotonic() < self._redis_restarts.due:
            return
        try:
            srv.restart()
            self._redis_restarts.delay = 0.0
            say(f"Redis restarted (pid {srv.pid}, data in {srv.data_dir})")
        except RedisServerError as exc:
            delay = self._redis_restarts.died(0.0)
            say(f"Redis will not start ({exc}); trying again in {delay:g} s")

    def _shutdown(self) -> None:
        procs = [s.proc for s in self.slots if s.proc is not None]
        for p in procs:
            with contextlib.suppress(ProcessLookupError):
                p.terminate()
        deadline = time.monotonic() + STOP_TIMEOUT_S
        for p in procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        if self.redis is not None:
            self.redis.stop()
