"""Where an experiment's jobs run: in this process, a local process pool, or a Ray cluster.

Every backend maps jobs to results the same way — ``fn(*args, sink)`` for each ``args``,
results in job order — and passes whatever a job puts into its ``sink`` to the driver's
``on_message`` as it arrives (progress, and with Ray the episodes themselves). The driver alone
decides what goes into the SQLite store, so the store needs no shared filesystem:

* :class:`PoolBackend` (the default, nothing to install): a spawn process pool on this machine;
  with one worker or one job, the jobs run in this process. Workers write their episodes to the
  store themselves (``shared_store``), one transaction per chunk, as before.
* :class:`RayBackend` (``pip install 'evade[ray]'``): each job a Ray task on a local Ray or on
  the cluster at ``address`` (or ``RAY_ADDRESS``). Tasks send each chunk of episodes and their
  weights back to the driver, which writes them to the one store.

A job draws only from its own seed's streams, so the results do not depend on the backend.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import queue as q
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, Protocol, TypeVar

from common.processes import spawn, terminate_all

T = TypeVar("T")
OnMessage = Callable[[Any], None]
BACKENDS = ("pool", "ray")


class Sink(Protocol):
    """What a job sends its messages through (``put`` is all it needs)."""

    def put(self, item: Any) -> None:
        """Send ``item`` to the driver's ``on_message``."""


@dataclass(frozen=True)
class Chunk:
    """A chunk of episodes a remote job ships to the driver: the run and the keyword arguments
    of :meth:`harness.runs.store.RunStore.add_episodes`."""

    run_id: str
    fields: dict[str, Any]


class Backend(ABC):
    """Runs jobs and relays their messages; use as a context manager (``close`` at the end)."""

    name: str = ""
    #: True: jobs run on this machine and may write to the SQLite store themselves.
    shared_store: bool = True

    @abstractmethod
    def map(
        self, fn: Callable[..., T], jobs: Sequence[tuple[Any, ...]], on_message: OnMessage
    ) -> list[T]:
        """Run ``fn(*args, sink)`` for every ``args`` of ``jobs``; results in job order.

        Every ``sink.put(m)`` of a job reaches ``on_message(m)`` in the driver's thread, in the
        order that job sent them, before ``map`` returns.
        """

    def close(self) -> None:  # noqa: B027 (optional hook: most backends hold nothing)
        """Release what the backend started (processes, a Ray connection)."""

    def describe(self) -> str:
        """One line: where the jobs run."""
        return self.name

    def __enter__(self) -> Backend:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class _Direct:
    """A sink that hands every message to ``on_message`` at once (jobs in the driver)."""

    def __init__(self, on_message: OnMessage) -> None:
        self.on_message = on_message

    def put(self, item: Any) -> None:
        self.on_message(item)


def _drain(source: Any, on_message: OnMessage, block: float = 0.0) -> None:
    """Pass queued messages on; wait up to ``block`` s for the first one."""
    timeout = block
    while True:
        try:
            item = source.get(timeout=timeout) if timeout else source.get_nowait()
        except (q.Empty, EOFError, OSError):
            return
        timeout = 0.0
        on_message(item)


def exit_with_parent(parent: int) -> None:
    """Pool initializer: a worker ends when the process that started the run is gone."""

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


class PoolBackend(Backend):
    """A spawn process pool of ``workers`` processes on this machine (in-process for one)."""

    name = "pool"
    shared_store = True

    def __init__(self, workers: int = 1) -> None:
        self.workers = max(1, int(workers))

    def describe(self) -> str:
        """Where the jobs run."""
        return f"pool ({self.workers} worker{'s' if self.workers != 1 else ''})"

    def map(
        self, fn: Callable[..., T], jobs: Sequence[tuple[Any, ...]], on_message: OnMessage
    ) -> list[T]:
        """See :meth:`Backend.map`."""
        if self.workers <= 1 or len(jobs) <= 1:
            direct = _Direct(on_message)
            return [fn(*args, direct) for args in jobs]
        ctx = mp.get_context("spawn")  # numba and forked threads do not mix
        results: dict[int, T] = {}
        with (
            ctx.Manager() as manager,
            ProcessPoolExecutor(
                max_workers=min(self.workers, len(jobs)),
                mp_context=ctx,
                initializer=exit_with_parent,
                initargs=(os.getpid(),),
            ) as pool,
        ):
            sink = manager.Queue(maxsize=10_000)
            pending = {pool.submit(fn, *args, sink): i for i, args in enumerate(jobs)}
            while pending:
                _drain(sink, on_message, block=0.2)
                for fut in [f for f in pending if f.done()]:
                    results[pending.pop(fut)] = fut.result()
            _drain(sink, on_message)
        return [results[i] for i in range(len(jobs))]


class RayNotInstalledError(RuntimeError):
    """``--backend ray`` without Ray installed."""


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RayNotInstalledError(
            "--backend ray needs Ray: pip install 'evade[ray]' (or 'ray[default]>=2.40,<3')"
        ) from None
    return ray


class RayBackend(Backend):
    """Each job a Ray task (1 CPU each) on the cluster at ``address`` or a local Ray.

    ``address``: ``"auto"`` or ``"HOST:PORT"`` of a running cluster (``ray start --head``);
    ``None`` uses ``RAY_ADDRESS`` if set, else starts a local Ray of ``num_cpus`` CPUs for this
    run. The connection is made on the first :meth:`map` and closed by :meth:`close`.
    ``runtime_env`` is passed to ``ray.init`` (e.g. ``{"working_dir": "."}`` when the nodes do
    not have evade installed).
    """

    name = "ray"
    shared_store = False

    def __init__(
        self,
        address: str | None = None,
        *,
        num_cpus: int | None = None,
        runtime_env: dict[str, Any] | None = None,
    ) -> None:
        self.address = address or os.environ.get("RAY_ADDRESS") or None
        self.num_cpus = num_cpus
        self.runtime_env = runtime_env
        self._ray: Any = None
        self._owns = False

    def describe(self) -> str:
        """Where the jobs run."""
        if self._ray is None:
            return f"ray ({self.address or 'local'})"
        nodes = [n for n in self._ray.nodes() if n.get("Alive")]
        cpus = sum(n.get("Resources", {}).get("CPU", 0) for n in nodes)
        return f"ray ({self.address or 'local'}: {len(nodes)} nodes, {cpus:g} CPUs)"

    def _connect(self) -> Any:
        if self._ray is not None:
            return self._ray
        ray = _import_ray()
        if not ray.is_initialized():
            kw: dict[str, Any] = {"log_to_driver": False, "include_dashboard": False}
            if self.runtime_env:
                kw["runtime_env"] = self.runtime_env
            if self.address:
                ray.init(address=self.address, **kw)
            else:
                ray.init(num_cpus=self.num_cpus, **kw)
            self._owns = True
        self._ray = ray
        return ray

    def map(
        self, fn: Callable[..., T], jobs: Sequence[tuple[Any, ...]], on_message: OnMessage
    ) -> list[T]:
        """See :meth:`Backend.map`."""
        if not jobs:
            return []
        ray = self._connect()
        from ray.util.queue import Queue

        sink = Queue(maxsize=10_000, actor_options={"num_cpus": 0})
        task = ray.remote(num_cpus=1, max_retries=0)(fn)
        refs = [task.remote(*args, sink) for args in jobs]
        index = {ref: i for i, ref in enumerate(refs)}
        results: dict[int, T] = {}
        pending = list(refs)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1, timeout=0.2)
                _drain(sink, on_message)
                for ref in ready:
                    results[index[ref]] = ray.get(ref)
            _drain(sink, on_message)  # a task's puts return before the task does
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            sink.shutdown()
        return [results[i] for i in range(len(jobs))]

    def close(self) -> None:
        """Disconnect; a local Ray started for this run stops with it."""
        if self._ray is not None and self._owns:
            self._ray.shutdown()
        self._ray, self._owns = None, False


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _ray_cli() -> str:
    exe = Path(sys.executable).with_name("ray")
    return str(exe) if exe.exists() else (shutil.which("ray") or "ray")


@contextlib.contextmanager
def local_cluster(nodes: int = 2, *, log_dir: str | None = None) -> Iterator[str]:
    """A Ray cluster of ``nodes`` nodes of 1 CPU each on this machine (127.0.0.1 only), as
    ``ray start --head`` and ``ray start --address`` start one; yields its address.

    Each node is a ``ray start --block`` in its own process group, at ``nice 15``; at the end
    exactly those groups are stopped (no ``ray stop``, which would end every Ray here). Ray's
    token authentication gets a fresh token in ``RAY_AUTH_TOKEN``, set in this process while
    the cluster lives (so drivers started here, in-process or as commands, can join). For
    tests and benchmarks; a real cluster is started by hand (docs/ray.md)."""
    tmp = tempfile.mkdtemp(prefix="evray-", dir=log_dir or "/tmp")  # short: Ray's socket paths
    port = _free_port()
    address = f"127.0.0.1:{port}"
    saved_token = os.environ.get("RAY_AUTH_TOKEN")
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)  # this cluster's, nothing in ~/.ray
    common = [
        "--num-cpus",
        "1",
        "--node-ip-address",
        "127.0.0.1",
        "--block",
        "--disable-usage-stats",
    ]
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    env["RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S"] = "0"  # no Serve to drain: stop at once
    env.pop("RAY_ADDRESS", None)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        for i in range(nodes):
            role = (
                ["--head", "--port", str(port), "--include-dashboard", "false", "--temp-dir", tmp]
                if i == 0
                else ["--address", address]
            )
            ports = [
                "--dashboard-agent-listen-port",
                str(_free_port()),
                "--metrics-export-port",
                str(_free_port()),
            ]
            argv = ["nice", "-n", "15", _ray_cli(), "start", *role, *common, *ports]
            procs.append(spawn(argv, log=Path(tmp) / f"node{i}.log", env=env))
            _wait_nodes(address, i + 1, procs, tmp)
        yield address
    finally:
        terminate_all(procs, grace=30)
        shutil.rmtree(tmp, ignore_errors=True)
        if saved_token is None:
            os.environ.pop("RAY_AUTH_TOKEN", None)
        else:
            os.environ["RAY_AUTH_TOKEN"] = saved_token


def _wait_nodes(
    address: str, n: int, procs: list[subprocess.Popen[bytes]], tmp: str, timeout: float = 120
) -> None:
    """Until ``n`` nodes are alive in the cluster at ``address`` (polled through ``ray
    status``), or fail with the nodes' logs."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(p.poll() is not None for p in procs):
            break
        st = subprocess.run(
            [_ray_cli(), "status", "--address", address], capture_output=True, text=True, timeout=60
        )
        if st.returncode == 0 and st.stdout.count("node_") >= n:
            return
    logs = "\n".join(p.read_text(errors="replace")[-2000:] for p in Path(tmp).glob("node*.log"))
    raise RuntimeError(f"Ray cluster at {address} did not reach {n} nodes:\n{logs}")


def make_backend(name: str, *, workers: int = 1, address: str | None = None) -> Backend:
    """The backend ``name`` (``pool`` or ``ray``); ``address`` is Ray's (``--ray-address``)."""
    if name == "pool":
        return PoolBackend(workers)
    if name == "ray":
        _import_ray()  # fail before any run starts
        return RayBackend(address, num_cpus=None if address else workers)
    raise ValueError(f"unknown backend {name!r} (expected one of {', '.join(BACKENDS)})")


def add_backend_args(p: Any) -> None:
    """``--backend pool|ray`` and ``--ray-address`` on an argparse parser."""
    p.add_argument(
        "--backend",
        choices=BACKENDS,
        default="pool",
        help="where the seeds' jobs run: a process pool here (default) or Ray (evade[ray])",
    )
    p.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDR",
        help="join this Ray cluster (HOST:PORT or auto; default: RAY_ADDRESS, else a local Ray)",
    )


def backend_from_args(args: Any, *, workers: int) -> Backend:
    """The backend that :func:`add_backend_args`'s options name (``args.backend``,
    ``args.ray_address``); ``workers`` sizes the pool, or the local Ray started without an
    address. Raises :class:`RayNotInstalledError` for ``ray`` without Ray."""
    return make_backend(
        getattr(args, "backend", "pool") or "pool",
        workers=workers,
        address=getattr(args, "ray_address", None),
    )
