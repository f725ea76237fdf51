"""``sitecustomize`` of :mod:`benchmarks.wire_gc_pauses`' runs (copied there as
``sitecustomize.py`` on ``PYTHONPATH``, so it loads in every Python process of the run: the
``evade`` ground station, the emulator, the link router).

Each process appends one JSON line per full (generation 2) collection to
``$EVADE_GC_PROBE_DIR/<pid>.jsonl``: the wall time it ended (``time.monotonic``, s), its pause
(wall ms, from the ``gc.callbacks`` start to stop) and the objects in the permanent generation
then (``gc.get_freeze_count``: > 0 once the process froze its heap, common/gc_pauses.py). The
first line names the process (its command line, from ``/proc/self/cmdline``).
"""

from __future__ import annotations

import gc
import json
import os
import sys
import time

_DIR = os.environ.get("EVADE_GC_PROBE_DIR")
if _DIR:
    _out = open(os.path.join(_DIR, f"{os.getpid()}.jsonl"), "a", buffering=1)  # noqa: SIM115
    try:  # the whole command line (sys.argv is not yet the module's path under ``-m``)
        with open("/proc/self/cmdline", "rb") as _fh:
            _argv = [a.decode(errors="replace") for a in _fh.read().split(b"\0") if a][:4]
    except OSError:
        _argv = sys.argv[:4]
    _out.write(json.dumps({"argv": _argv}) + "\n")
    _start = [0.0]

    def _probe(phase: str, info: dict) -> None:
        if info.get("generation") != 2:
            return
        if phase == "start":
            _start[0] = time.perf_counter()
            return
        pause = (time.perf_counter() - _start[0]) * 1e3
        _out.write(json.dumps({"t": round(time.monotonic(), 4), "pause_ms": round(pause, 2),
                               "frozen": gc.get_freeze_count()}) + "\n")  # fmt: skip

    gc.callbacks.append(_probe)
