"""The live view's process: ``python -m harness.flight.live_view_server`` (docs/live_view.md).

Started by :class:`harness.flight.live_view.LiveView` through :func:`common.processes.spawn`, so
the page's clients share neither the process nor the event loop of the ground station. It serves
HTTP on 127.0.0.1 only, from one asyncio loop of its own, and takes the ground station's updates
from a unix SOCK_SEQPACKET socket (JSON objects, one per line, up to 64 per message:
:mod:`harness.flight.live_view_model`), :data:`NICE` levels nicer than the ground station: it
listens on ``--ipc PATH`` (a 0700 folder of the ground station's), accepts one connection, and
only from its parent's pid (SO_PEERCRED). The end of that connection (the run ended, or the
ground station died) ends the view: open pages get a last message (``closed``), up to
``--linger`` wall s, and the process exits.

Protection against its clients (all in wall seconds, the view being a wall-clock thing):

* at most ``--max-connections`` open connections (64); the next one gets ``503`` and is closed;
* a request's line and headers must arrive within ``--header-timeout`` s (5), at most 16 KiB;
* every write must drain within ``--write-timeout`` s (5), else the client is dropped;
* each ``/events`` client has a queue of at most ``--client-queue`` messages (8, 0.8 s of the
  stream): a client whose queue is full (it does not read) is dropped, never buffered further.

Its first line on stdout is ``{"port": P, "pid": N}`` once it serves (or ``{"error": "..."}``
and exit status 2). Its counters (:meth:`ViewServer.status`) go back on the update socket when
the parent sends ``{"k": "status"}`` (so a full connection cap cannot hide them), and are served
on ``/status`` too.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import socket
import struct
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from harness.flight.live_view_model import ViewModel

HOST = "127.0.0.1"
PUMP_S = 0.1
"""Wall s between event-stream messages (at most one per client per PUMP_S)."""
KEEPALIVE_S = 15.0
"""Wall s of silence after which an event stream gets a comment line."""
HEAD_LIMIT = 16 * 1024
"""Bytes a request's line and headers may take."""
SNDBUF = 64 * 1024
"""Send buffer of each client socket (bytes): what the kernel holds for a client that does not
read, before the client's queue starts to fill."""
NICE = 5
"""Nice levels the view process adds to its own (the ground station's) at its start."""
PAGE = Path(__file__).with_name("live_view.html")
"""The page: one self-contained HTML file (inline CSS, SVG and script)."""


class _Client:
    """One ``/events`` client: its cursor into the model and its bounded queue."""

    def __init__(self, size: int, writer: asyncio.StreamWriter) -> None:
        self.cur: dict[str, int] = {}
        self.queue: asyncio.Queue[bytes | None] = asyncio.Queue(maxsize=size)
        self.writer = writer
        self.dropped = False
        self.why = ""  # why it was dropped: "left" (it ended), "slow_dropped", "write_dropped"


class ViewServer:
    """The HTTP side and the update socket of one view process (see the module doc)."""

    def __init__(self, model: ViewModel, args: argparse.Namespace) -> None:
        self.model, self.args = model, args
        self.page = PAGE.read_bytes()
        self.count: Counter[str] = Counter()  # connections, refused, timed_out, ...
        self.open = 0  # connections open now
        self.clients: list[_Client] = []
        self._seen = -1  # the model's seq at the last pump
        self.done = asyncio.Event()  # the updates ended

    # -- the ground station's updates --------------------------------------------------------

    def on_readable(self, conn: socket.socket) -> None:
        """Every message waiting on the update socket, applied in order; EOF ends the view."""
        while True:
            try:
                data = conn.recv(1 << 16)
            except BlockingIOError:
                return
            except OSError:
                data = b""
            if not data:
                asyncio.get_running_loop().remove_reader(conn.fileno())
                self.model.close()
                self.done.set()
                return
            for line in data.split(b"\n"):  # one message: up to 64 updates, one per line
                self.count["updates"] += 1
                try:
                    item = json.loads(line)
                except ValueError:
                    self.model.bad += 1
                    continue
                if isinstance(item, dict) and item.get("k") == "status":  # the parent asks
                    with contextlib.suppress(OSError):  # full: it asks again
                        conn.send(json.dumps({"status": self.status()}).encode())
                    continue
                self.model.apply(item if isinstance(item, dict) else {})

    async def pump(self) -> None:
        """Every PUMP_S: a message into each event client's queue when the picture changed."""
        while True:
            if self.model.seq != self._seen:
                self._seen = self.model.seq
                encoded: dict[tuple[int, ...], bytes] = {}
                for c in list(self.clients):
                    key = self.model.cursor(c.cur)
                    if key not in encoded:
                        encoded[key] = b"data: " + json.dumps(self.model.message(c.cur)).encode()
                    else:
                        self.model.message(c.cur)  # the same cursor moves the same way
                    try:
                        c.queue.put_nowait(encoded[key] + b"\n\n")
                    except asyncio.QueueFull:  # it does not read: dropped, not buffered
                        self._drop(c, "slow_dropped")
            if self.model.closing:
                for c in list(self.clients):
                    with contextlib.suppress(asyncio.QueueFull):
                        c.queue.put_nowait(None)
                return
            await asyncio.sleep(PUMP_S)

    def _drop(self, c: _Client, why: str) -> None:
        """Forget an event client; one that does not read is cut at once (no flush)."""
        if c.dropped:
            return
        c.dropped, c.why = True, why
        self.count[why] += 1
        with contextlib.suppress(ValueError):
            self.clients.remove(c)
        if why != "left":
            c.writer.transport.abort()
        with contextlib.suppress(asyncio.QueueFull):
            c.queue.put_nowait(None)

    # -- HTTP --------------------------------------------------------------------------------

    async def handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        """One connection: the cap, the request's deadline, the response, the close."""
        self.count["connections"] += 1
        self.open += 1
        sock = writer.get_extra_info("socket")
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF)
        cut = True  # abort (no flush) unless the response went out whole
        try:
            if self.open > self.args.max_connections:
                self.count["refused"] += 1
                await self._send(writer, 503, b"too many connections\n", "text/plain")
                cut = False
                return
            try:
                head = await asyncio.wait_for(
                    reader.readuntil(b"\r\n\r\n"), self.args.header_timeout
                )
            except TimeoutError:
                self.count["timed_out"] += 1
                return
            except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, OSError):
                self.count["bad_requests"] += 1
                return
            cut = not await self._respond(head, writer)
        except TimeoutError:  # a write that did not drain in time
            self.count["write_dropped"] += 1
        except OSError:  # reset by the client, or cut by _drop
            pass
        finally:
            self.open -= 1
            if cut:
                writer.transport.abort()
            else:
                writer.close()

    async def _respond(self, head: bytes, writer: asyncio.StreamWriter) -> bool:
        """Answer one request; False if the connection is to be cut (a dropped client)."""
        lines = head.decode("latin-1").split("\r\n")
        parts = lines[0].split(" ")
        headers = {}
        for line in lines[1:]:
            name, _, value = line.partition(":")
            headers[name.strip().lower()] = value.strip()
        if len(parts) != 3 or not parts[2].startswith("HTTP/"):
            await self._send(writer, 400, b"bad request\n", "text/plain")
            return True
        if parts[0] != "GET":
            await self._send(writer, 405, b"GET only\n", "text/plain")
            return True
        host = headers.get("host", "").rsplit(":", 1)[0]
        if host not in ("127.0.0.1", "localhost"):  # DNS rebinding: only loopback names
            await self._send(writer, 403, b"loopback only\n", "text/plain")
            return True
        path = parts[1].split("?", 1)[0]
        if path in ("/", "/index.html"):
            await self._send(writer, 200, self.page, "text/html; charset=utf-8")
        elif path == "/state.json":
            body = {**self.model.snapshot(), "pid": os.getpid()}
            await self._send(writer, 200, json.dumps(body).encode(), "application/json")
        elif path == "/status":
            await self._send(writer, 200, json.dumps(self.status()).encode(), "application/json")
        elif path == "/events":
            return await self._events(writer)
        else:
            await self._send(writer, 404, b"not found\n", "text/plain")
        return True

    def status(self) -> dict[str, Any]:
        """The counters: connections, refused (over the cap), timed_out (headers), slow_dropped
        (full queue), write_dropped (a write not drained in time), open, clients, ..."""
        return {
            **self.count, "open": self.open, "clients": len(self.clients), "pid": os.getpid(),
            "sync": self.model.sync, "bad_updates": self.model.bad, "seq": self.model.seq,
        }  # fmt: skip

    async def _send(self, w: asyncio.StreamWriter, code: int, body: bytes, ctype: str) -> None:
        reason = {200: "OK", 400: "Bad Request", 403: "Forbidden", 404: "Not Found",
                  405: "Method Not Allowed", 503: "Service Unavailable"}[code]  # fmt: skip
        w.write(
            f"HTTP/1.0 {code} {reason}\r\nServer: evade-live-view\r\nContent-Type: {ctype}\r\n"
            f"Content-Length: {len(body)}\r\nCache-Control: no-store\r\n"
            f"Connection: close\r\n\r\n".encode()
            + body
        )
        await asyncio.wait_for(w.drain(), self.args.write_timeout)

    async def _events(self, w: asyncio.StreamWriter) -> bool:
        """The event stream until the run ends; False if the client was dropped."""
        w.write(
            b"HTTP/1.0 200 OK\r\nServer: evade-live-view\r\nContent-Type: text/event-stream\r\n"
            b"Cache-Control: no-store\r\nConnection: close\r\n\r\n"
        )
        c = _Client(self.args.client_queue, w)
        c.queue.put_nowait(b"data: " + json.dumps(self.model.message(c.cur)).encode() + b"\n\n")
        self.clients.append(c)
        try:
            while not c.dropped:
                try:
                    msg = await asyncio.wait_for(c.queue.get(), KEEPALIVE_S)
                except TimeoutError:
                    msg = b": keep-alive\n\n"
                if msg is None or c.dropped:
                    break
                w.write(msg)
                await asyncio.wait_for(w.drain(), self.args.write_timeout)
        except TimeoutError:
            self._drop(c, "write_dropped")
        finally:
            self._drop(c, "left")
        return c.why == "left"


async def _listen_feed(args: argparse.Namespace) -> socket.socket:
    """The update socket: listen on ``--ipc``, accept one connection from the parent only."""
    ls = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    ls.bind(args.ipc)
    ls.listen(1)
    ls.setblocking(False)
    return ls


def _peer_pid(conn: socket.socket) -> int:
    cred = conn.getsockopt(socket.SOL_SOCKET, socket.SO_PEERCRED, struct.calcsize("3i"))
    return int(struct.unpack("3i", cred)[0])


async def serve(args: argparse.Namespace) -> int:
    """Bind, say the port, take the parent's updates, serve until they end (+ linger)."""
    with contextlib.suppress(OSError):  # the flight first: the view yields the cores to it
        os.nice(NICE)
    model = ViewModel(json.loads(args.static))
    view = ViewServer(model, args)
    try:
        server = await asyncio.start_server(
            view.handle, HOST, args.port, limit=HEAD_LIMIT, backlog=128
        )
        feed = await _listen_feed(args)
    except (OSError, OverflowError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        print(json.dumps({"error": f"--view-port {args.port}: cannot serve on {HOST}: {why}"}))
        return 2
    port = server.sockets[0].getsockname()[1]
    print(json.dumps({"port": port, "pid": os.getpid()}), flush=True)
    loop = asyncio.get_running_loop()
    try:
        conn, _ = await asyncio.wait_for(loop.sock_accept(feed), args.accept_timeout)
    except TimeoutError:
        return 3
    finally:
        feed.close()
    if _peer_pid(conn) != os.getppid():  # only the ground station that started it
        conn.close()
        return 3
    conn.setblocking(False)
    loop.add_reader(conn.fileno(), view.on_readable, conn)
    pump = asyncio.create_task(view.pump())
    await view.done.wait()
    with contextlib.suppress(TimeoutError):
        await asyncio.wait_for(pump, args.linger)
    deadline = loop.time() + args.linger  # open pages get their last message
    while view.clients and loop.time() < deadline:
        await asyncio.sleep(0.02)
    server.close()
    conn.close()
    return 0


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    """The view process's options (all wall seconds where times)."""
    p = argparse.ArgumentParser(prog="python -m harness.flight.live_view_server")
    p.add_argument("--port", type=int, default=0)
    p.add_argument("--ipc", required=True, help="unix socket path for the updates")
    p.add_argument("--static", required=True, help="the scenario's page data (JSON)")
    p.add_argument("--max-connections", type=int, default=64)
    p.add_argument("--header-timeout", type=float, default=5.0)
    p.add_argument("--write-timeout", type=float, default=5.0)
    p.add_argument("--client-queue", type=int, default=8)
    p.add_argument("--linger", type=float, default=1.0)
    p.add_argument("--accept-timeout", type=float, default=60.0)
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the view process."""
    try:
        return asyncio.run(serve(parse(argv)))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
