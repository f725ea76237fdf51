"""CPU seconds per process of a run, read from Linux ``/proc/<pid>/stat``, named by role.

A run's processes are this process (the ground station: MAVSDK 4.x is a native library inside
it, so its threads are counted here) and its descendants, named from their command lines as
evade starts them:

* ``python -m sim_bridge`` — the emulated PX4s of a pair (one process for f and e;
  :func:`harness.flight.provision.emulated_vehicles`);
* ``python -m sim_bridge --px4`` — evade's JSBSim HIL simulator of PX4 SITL
  (:meth:`harness.autopilots.sitl.Px4Sitl._start_sim`);
* ``.../bin/px4 -d -i N ...`` — PX4 SITL instance N (:meth:`harness.autopilots.sitl.Px4Sitl.
  _spawn`; PX4 v1.16.0 ``platforms/posix/src/px4/common/main.cpp`` parses ``-i``);
* ``python -m groundstation.link_router`` — the link router
  (:meth:`groundstation.router_client.LinkRouter.start`).

A process of no known role counts for its nearest named ancestor (PX4's ``rcS`` shell and its
``px4-*`` clients for their PX4). Each process counts utime + stime and, except this one,
cutime + cstime (children it reaped: a client that ended within the window); this process's
own reaped children are not the ground station's work. ``/proc/<pid>/stat`` fields 14–17
(proc(5)), in clock ticks of ``SC_CLK_TCK``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

GROUND_STATION = "ground station"
ROUTER = "link router"
HIL = "HIL simulator"
EMULATOR = "emulator"
PX4 = "PX4"
_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _stat(pid: int) -> tuple[int, int, int] | None:
    """(ppid, own ticks utime + stime, reaped children's ticks cutime + cstime); None if gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text(encoding="ascii", errors="replace")
    except OSError:
        return None
    f = text.rsplit(")", 1)[1].split()  # after "pid (comm)": f[0] is field 3, state
    return int(f[1]), int(f[11]) + int(f[12]), int(f[13]) + int(f[14])


def _cmdline(pid: int) -> list[str]:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    return [a.decode(errors="replace") for a in raw.split(b"\0") if a]


def role(argv: list[str]) -> str | None:
    """The role of a process from its command line, None when it has none of its own."""
    if not argv:
        return None
    if "groundstation.link_router" in argv:
        return ROUTER
    if "sim_bridge" in argv:
        return HIL if "--px4" in argv else EMULATOR
    if Path(argv[0]).name == "px4" and "-i" in argv[:-1]:
        return f"{PX4} {argv[argv.index('-i') + 1]}"
    return None


def descendants(root: int) -> dict[int, int]:
    """Every live descendant of ``root``: pid → ppid (one walk of /proc)."""
    parent: dict[int, int] = {}
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            st = _stat(int(entry.name))
            if st is not None:
                parent[int(entry.name)] = st[0]
    out: dict[int, int] = {}
    frontier = [root]
    while frontier:
        p = frontier.pop()
        for child, pp in parent.items():
            if pp == p and child not in out:
                out[child] = pp
                frontier.append(child)
    return out


@dataclass
class ProcessSet:
    """The processes of a run, found once (when the episodes have begun) and named by role."""

    root: int
    names: dict[int, str] = field(default_factory=dict)

    @classmethod
    def find(cls, root: int | None = None) -> ProcessSet:
        """This process and its live descendants, each named by its own role or, without one,
        by its nearest named ancestor's; processes of several instances of one role (two
        emulators, ``--pairs``) are numbered ``emulator 0``, ``emulator 1`` in pid order."""
        root = os.getpid() if root is None else root
        tree = descendants(root)
        own = {pid: role(_cmdline(pid)) for pid in tree}
        names: dict[int, str] = {root: GROUND_STATION}
        for pid in sorted(tree):
            p, name = pid, own[pid]
            while name is None and p in tree:
                p = tree[p]
                name = own.get(p) if p in tree else None
            names[pid] = name or f"other ({p})"
        for base in (EMULATOR, ROUTER, HIL):
            pids = sorted({pid for pid, n in names.items() if n == base and own.get(pid) == n})
            if len(pids) > 1:
                for i, top in enumerate(pids):
                    for pid, n in names.items():
                        if pid == top or _ancestor(tree, pid, top):
                            names[pid] = f"{n} {i}"
        return cls(root, names)

    def sample(self) -> dict[str, float]:
        """CPU seconds so far by name (processes that have gone since are left out: their
        reaped time is in their parent's children's ticks when the parent is one of ours)."""
        out: dict[str, float] = {}
        for pid, name in self.names.items():
            st = _stat(pid)
            if st is None:
                continue
            ticks = st[1] + (st[2] if pid != self.root else 0)
            out[name] = out.get(name, 0.0) + ticks / _TICK
        return out


def _ancestor(tree: dict[int, int], pid: int, top: int) -> bool:
    while pid in tree:
        pid = tree[pid]
        if pid == top:
            return True
    return False


@dataclass
class Mark:
    """One look at the run: wall s (monotonic), autopilot s flown so far, CPU s by process."""

    wall: float
    autopilot_s: float
    cpu: dict[str, float]


class EpisodeWindow:
    """CPU per autopilot second over a run's episodes, from marks taken as episodes end.

    Pass :meth:`on_episode` as ``fly``'s ``on_episode``: the first call finds the processes and
    takes the first mark (episode 1's end), every later call the last; the window is episodes
    2..N, their resets between them included. A look is a few small /proc reads (the walk of
    /proc happens once), in the ground station's event loop.
    """

    def __init__(self) -> None:
        self.procs: ProcessSet | None = None
        self.first: Mark | None = None
        self.last: Mark | None = None
        self.episodes = 0

    def on_episode(self, result: object) -> None:
        """``fly``'s episode hook: ``result`` is its :class:`harness.flight.result.FlyResult`."""
        if self.procs is None:
            self.procs = ProcessSet.find()
        ap = float(getattr(result, "autopilot_s", 0.0))
        mark = Mark(time.monotonic(), ap, self.procs.sample())
        self.episodes += 1
        if self.first is None:
            self.first = mark
        else:
            self.last = mark

    def per_autopilot_s(self) -> dict[str, float] | None:
        """CPU s per autopilot s by process over the window; None before two episodes ended."""
        if self.first is None or self.last is None:
            return None
        ap = self.last.autopilot_s - self.first.autopilot_s
        if ap <= 0:
            return None
        return {
            name: (self.last.cpu[name] - self.first.cpu[name]) / ap
            for name in self.last.cpu
            if name in self.first.cpu
        }

    def autopilot_s(self) -> float:
        """Autopilot s of the window (0 before two episodes ended)."""
        if self.first is None or self.last is None:
            return 0.0
        return self.last.autopilot_s - self.first.autopilot_s

    def wall_s(self) -> float:
        """Wall s of the window (0 before two episodes ended)."""
        if self.first is None or self.last is None:
            return 0.0
        return self.last.wall - self.first.wall
