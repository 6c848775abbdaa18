"""Whether a TCP port is free to listen on, and if not, which program holds it (Linux's /proc:
the listening socket's inode in /proc/net/tcp{,6}, then the process with that socket open), so
that `rayfarm up` refuses a busy port before it starts anything, naming the holder."""

from __future__ import annotations

import contextlib
import errno
import os
import socket
from pathlib import Path

LISTEN = "0A"  # /proc/net/tcp's st for TCP_LISTEN


def bind_error(host: str, port: int) -> OSError | None:
    """None if `host:port` can be listened on now, else the bind's error. SO_REUSEADDR, as
    uvicorn binds, so a port left in TIME_WAIT counts as free, as it is for uvicorn."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as err:
            return err
    return None


def _listening_inodes(port: int) -> set[str]:
    inodes = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with contextlib.suppress(OSError):
            for line in Path(table).read_text().splitlines()[1:]:
                fields = line.split()
                local, state, inode = fields[1], fields[3], fields[9]
                if state == LISTEN and int(local.rsplit(":", 1)[1], 16) == port:
                    inodes.add(inode)
    return inodes


def holder(port: int) -> str | None:
    """'pid N (command line)' of a process listening on `port`, or None if /proc cannot tell
    (another user's process, or not Linux)."""
    wanted = {f"socket:[{i}]" for i in _listening_inodes(port)}
    if not wanted:
        return None
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for fd in (proc / "fd").iterdir():
                if os.readlink(fd) in wanted:
                    cmd = (proc / "cmdline").read_bytes().replace(b"\0", b" ").strip()
                    return f"pid {proc.name} ({cmd.decode(errors='replace')[:200]})"
        except OSError:  # gone, or not ours to look at
            continue
    return None


def busy_port_message(host: str, port: int, err: OSError) -> str:
    """Why `host:port` cannot be listened on, naming what holds it when /proc tells."""
    if err.errno != errno.EADDRINUSE:
        return f"cannot listen on {host}:{port}: {err.strerror or err}"
    who = holder(port)
    return (f"port {port} ({host}) is in use by {who or 'another program'}; stop it, or give "
            "rayfarm another port with --port")  # fmt: skip
