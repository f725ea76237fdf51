"""Local port checks before PX4 SITL starts: what listens on TCP, what is free on UDP (Linux
``/proc/net/tcp{,6}``, else a connect)."""

from __future__ import annotations

import socket
from pathlib import Path


def tcp_listening(port: int) -> bool:
    """Whether something listens on TCP ``port`` (Linux /proc/net/tcp{,6}; else a connect)."""
    found = False
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(name).read_text().splitlines()[1:]
        except OSError:
            continue
        found = True
        for ln in lines:
            f = ln.split()
            if len(f) > 3 and f[3] == "0A" and int(f[1].rsplit(":", 1)[1], 16) == port:
                return True
    if found:
        return False
    with socket.socket() as s:  # pragma: no cover - non-Linux
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


def port_free(port: int, kind: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind(("127.0.0.1", port))  # fails too if PX4 holds 0.0.0.0:port
        except OSError:
            return False
    return True
