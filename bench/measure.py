"""Run a command and measure its wall time and memory: the same yardstick for every renderer."""

from __future__ import annotations

import os
import subprocess
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass
class Measured:
    """What one run of a command took. Memory in MiB, times in seconds."""

    returncode: int
    output: str  # stdout then stderr, as text
    wall_s: float  # time.perf_counter() around the child, from spawn to reaped
    peak_rss_tree_mib: float  # max over polls of the summed RSS of the child and its descendants
    maxrss_single_mib: float  # max VmHWM (per-process RSS high-water mark) of any process polled


def _ppid_map() -> dict[int, int]:
    """pid -> parent pid for every process visible in /proc."""
    out: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        # The command name may contain spaces and parentheses: fields start after the last ')'.
        out[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    return out


def _tree(root: int) -> set[int]:
    """root and all its descendants."""
    ppid = _ppid_map()
    pids, frontier = {root}, [root]
    while frontier:
        parent = frontier.pop()
        kids = [p for p, pp in ppid.items() if pp == parent and p not in pids]
        pids.update(kids)
        frontier += kids
    return pids


def _status_kib(pid: int, fields: tuple[str, ...]) -> dict[str, int]:
    """Some `VmXxx:  N kB` fields of /proc/pid/status; {} if the process is gone."""
    try:
        lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    except OSError:
        return {}
    return {k: int(v.split()[0]) for k, v in (ln.split(":", 1) for ln in lines) if k in fields}


def tree_memory_kib(root: int, hwm: dict[int, int]) -> int:
    """Summed RSS (KiB) of root's process tree now; updates hwm (pid -> VmHWM KiB) in place."""
    total = 0
    for pid in _tree(root):
        st = _status_kib(pid, ("VmRSS", "VmHWM"))
        total += st.get("VmRSS", 0)
        if "VmHWM" in st:
            hwm[pid] = max(hwm.get(pid, 0), st["VmHWM"])
    return total


def run_measured(cmd: list[str], poll_s: float = 0.2, cwd: str | Path | None = None) -> Measured:
    """Run cmd to completion, polling /proc for its process tree's memory every poll_s seconds.

    Memory is polled rather than taken from wait4()/getrusage(RUSAGE_CHILDREN).ru_maxrss: on Linux
    that value starts at the parent's own RSS when it forks (exec records the old mm's high-water
    mark), so it would report this benchmark's ~70 MiB of numpy and OpenImageIO. Polling can miss a
    peak shorter than poll_s, and after a process's last poll; one poll costs ~3 ms of CPU.
    """
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=err, stdin=subprocess.DEVNULL, cwd=cwd)
        peak = 0
        hwm: dict[int, int] = {}
        done = threading.Event()

        def poll() -> None:
            nonlocal peak
            while not done.is_set():
                peak = max(peak, tree_memory_kib(proc.pid, hwm))
                done.wait(poll_s)

        poller = threading.Thread(target=poll, daemon=True)
        poller.start()
        proc.wait()
        wall = time.perf_counter() - t0
        done.set()
        poller.join()
        out.seek(0)
        err.seek(0)
        text = out.read() + err.read()
    return Measured(
        returncode=proc.returncode,
        output=text,
        wall_s=wall,
        peak_rss_tree_mib=peak / 1024,
        maxrss_single_mib=max(hwm.values(), default=0) / 1024,
    )


def save_results(path: Path, res: dict) -> None:
    """Write a benchmark's results as JSON and say where."""
    import json

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res, indent=2, default=str) + "\n")
    print(f"\nresults: {path}")
