"""What the command line prints to: consoles sized for a terminal or a CI log, and progress as
a live rich bar on a terminal or as plain periodic lines anywhere else (CI logs, ``| cat``).

Used by every ``evade`` command (:mod:`harness.cli.commands`) and by
:mod:`harness.experiments.reproduce`.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

PROGRESS_EVERY = 10.0
"""Wall seconds between plain progress lines when stderr is not a terminal (CI logs, pipes);
the command line sets it from ``EVADE_PROGRESS_EVERY`` (:func:`configure`)."""


def configure(progress_every: float) -> None:
    """The interval of every plain progress line made from now on (wall s; the CLI's edge)."""
    global PROGRESS_EVERY
    PROGRESS_EVERY = progress_every


def make_console(stderr: bool = False, **kwargs: Any) -> Console:
    """A rich Console; on a non-terminal (a CI log, ``| cat``) 200 columns wide unless COLUMNS
    says otherwise, so tables keep one line a row instead of rich's 80-column default."""
    c = Console(stderr=stderr, **kwargs)
    if not c.is_terminal and "COLUMNS" not in os.environ:
        c = Console(stderr=stderr, width=200, **kwargs)
    return c


err = make_console(stderr=True, soft_wrap=True)  # errors stay on one line
out = make_console()


class PlainProgress(Progress):
    """A rich :class:`Progress` for a non-terminal: no live bar, plain lines instead.

    While started, a line every ``every`` wall seconds (and on :meth:`line`, and when stopped):
    each task's done/total and percentage, its ``info`` field if it has one, the elapsed time
    and an ETA from the average rate so far. Columns given are accepted and ignored.
    """

    def __init__(
        self,
        *columns: Any,
        console: Console,
        every: float | None = None,
        disable: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(*columns, console=console, disable=True, **kwargs)
        self.every = PROGRESS_EVERY if every is None else every
        self.quiet = disable
        self._halt = threading.Event()
        self._ticker: threading.Thread | None = None
        self._t0 = time.monotonic()

    def start(self) -> None:
        """Start the periodic lines (nothing if quiet)."""
        if self.quiet or self._ticker is not None:
            return
        self._t0 = time.monotonic()
        self._halt.clear()
        self._ticker = threading.Thread(target=self._tick, name="progress", daemon=True)
        self._ticker.start()

    def _tick(self) -> None:
        while not self._halt.wait(self.every):
            self.line()

    def stop(self) -> None:
        """Stop the periodic lines and print the last one."""
        if self._ticker is None:
            return
        self._halt.set()
        self._ticker.join(timeout=2 * self.every)
        self._ticker = None
        self.line()

    def line(self) -> None:
        """Print one progress line now (on the progress console, never cut)."""
        if self.quiet:
            return
        elapsed = time.monotonic() - self._t0
        parts = []
        with self._lock:
            tasks = [
                (t.description, t.completed, t.total, t.fields.get("info"))
                for t in self._tasks.values()
                if t.visible and t.total != 0
            ]
        for name, done, total, info in tasks:
            text = f"{name} {done:,.0f}"
            if total is not None:
                text += f"/{total:,.0f} ({100 * done / max(total, 1):.0f} %)"
                if 0 < done < total:
                    text += f", ETA {hms(elapsed * (total - done) / done)}"
            parts.append(text + (f" {info}" if info else ""))
        self.console.print(
            f"[{hms(elapsed)}] " + " | ".join(parts), markup=False, highlight=False, soft_wrap=True
        )


def hms(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def make_progress(*columns: Any, console: Console, disable: bool = False) -> Progress:
    """A live rich bar on a terminal, :class:`PlainProgress` lines anywhere else."""
    if console.is_terminal:
        return Progress(*columns, console=console, disable=disable)
    return PlainProgress(*columns, console=console, disable=disable)


@contextmanager
def phase_bars(totals: dict[str, int], quiet: bool = False) -> Iterator[Callable[[str, int], None]]:
    """A rich bar per phase (``totals``: phase → episodes); yields ``advance(label, n)``.

    Labels ending in "train" advance the "train" bar, all others the "test" bar.
    """
    bar = make_progress(
        TextColumn("{task.description:<8}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=err,
        disable=quiet,
    )
    with bar:
        tasks = {phase: bar.add_task(phase, total=n) for phase, n in totals.items()}

        def advance(label: str, n: int) -> None:
            phase = "train" if label.endswith("train") else "test"
            if phase in tasks:
                bar.advance(tasks[phase], n)

        yield advance
